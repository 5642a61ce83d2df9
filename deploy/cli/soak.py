"""``remanip soak``: the distributed system on a repeating path, measured against its floors (deploy/soak/runner.py).

Registered on the main typer app by :func:`register` (deploy/cli/__init__.py). Exit status: 0 every check passed,
1 a check failed (the table says which), 2 a usage error, 3 no check failed but one was not checked (for example
progress, in a run shorter than its window): never a pass.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import typer

from deploy.cli.exits import FAILED, NOT_CHECKED


def register(app: typer.Typer, fail: Callable[..., None], load_scenario: Callable[[str], object]) -> None:
    """Add the ``soak`` command to ``app``."""

    @app.command()
    def soak(
        duration: float = typer.Option(60.0, "--duration", help="Seconds of the system once every node is alive."),
        scenario: str = typer.Option("loop", "--scenario", "-s", help="Shipped scenario name or TOML file (one "
                                     "that repeats: loop)."),
        json_file: Path | None = typer.Option(None, "--json", help="Write the whole report (series included) here."),
        rt: bool = typer.Option(True, "--rt/--no-rt", help="SCHED_FIFO and mlockall for plant, arm and the floors "
                                "(on by default, as for remanip run: the soak measures run's default set-up)."),
        lowlatency: bool = typer.Option(False, "--lowlatency", help="Zenoh low-latency transport (already the mesh "
                                        "profile's; this adds it on any profile)."),
        two_host: bool = typer.Option(False, "--two-host", help="Soak the two-host profile on loopback (a router "
                                      "per host, nodes as clients; the arm-plant loop goes through router_rt) "
                                      "against the same bare floors: the loop latency's ratio to the ping-pong "
                                      "says what the routers cost."),
        pid_trigger: str | None = typer.Option(None, "--pid-trigger", help="Override ArmParams.pid_trigger: "
                                               "joint_state or clock."),
        tune: str | None = typer.Option(None, "--tune", help='Tuning overrides for the children, JSON: '
                                        '{"spin_s": 0.0002, "gc_in_slack": true, "protect": false, '
                                        '"protect_answer": false, "zenoh": {"path": value}, '
                                        '"cpus": {"plant": [1]}}.'),
        floor_seconds: float | None = typer.Option(None, "--floor-seconds", help="Seconds of each floor, before "
                                                   "and after the run (default: duration / 6 within [3, 10])."),
        no_floors: bool = typer.Option(False, "--no-floors", help="Skip the floors (no ratios)."),
        warmup: float = typer.Option(5.0, "--warmup", help="Seconds after start left out of the statistics."),
        sample_every: float = typer.Option(1.0, "--sample-every", help="Seconds between CPU / RSS samples."),
        record: Path | None = typer.Option(None, "--record", help="Also run the telemetry bridge, recording here."),
        bus: bool = typer.Option(False, "--bus/--no-bus", help="With --record: also the bus recorder, every message "
                                 "in RECORD/bus.mcap (deploy.bag; to measure its cost, A/B against a run without). "
                                 "[default: --no-bus]", show_default=False),
        port: int = typer.Option(0, "--port", help="First Zenoh port (0: a random free run of ports)."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress line on stderr during the set-up "
                                   "(there is none when stderr is not a terminal either)."),
    ) -> None:
        """Soak the distributed system (plant, arm, base over Zenoh) on a repeating path and report per task
        lateness, loop latency, loss per topic, CPU and RSS per process, each against its floor measured in the
        same run (a bare 1 kHz loop, a bare zenoh ping-pong); pass/fail on checks that hold on a shared machine
        (docs/performance.md), among them the gripper's excursion every minute: the largest distance [m] of the true
        gripper from the arm's reference, within the steady error + the base's travel while the arm holds + braking,
        its z part within the steady z error + 0.02 m (deploy/report/excursion.py)."""
        from common.errors import RemanipError
        from deploy.run.process import TUNING_KEYS
        from deploy.soak.analysis import table
        from deploy.soak.runner import SoakOptions
        from deploy.soak.runner import soak as run_soak

        sc = load_scenario(scenario)
        if not duration > 0:
            fail("--duration must be > 0 s")
        if warmup < 0 or not warmup < duration:
            fail(f"--warmup must be in [0, duration), got {warmup:g}")
        if not sample_every > 0:
            fail("--sample-every must be > 0 s")
        if floor_seconds is not None and not floor_seconds > 0:
            fail("--floor-seconds must be > 0 s")
        if pid_trigger not in (None, "joint_state", "clock"):
            fail(f"--pid-trigger must be joint_state or clock, got {pid_trigger!r}")
        if not getattr(sc, "repeat", False):
            typer.echo(f"soak: note: scenario {scenario} does not repeat: the run ends when its path is done",
                       err=True)
        if bus and record is None:
            fail("--bus records to RECORD/bus.mcap: it needs --record RECORD")
        if record is not None:
            from deploy.telemetry.recording import RecordingError, make_run_dir

            try:
                make_run_dir(record)
            except RecordingError as e:
                fail(f"--record {e}")
        tune_map = None
        if tune:
            try:
                tune_map = json.loads(tune)
            except ValueError as e:
                fail(f"--tune is not JSON: {e}")
            if not isinstance(tune_map, dict) or set(tune_map) - set(TUNING_KEYS):
                fail(f"--tune must be a JSON map of {', '.join(TUNING_KEYS)}; got {tune!r}")
        opts = SoakOptions(scenario=scenario, duration=duration, rt=rt, lowlatency=lowlatency, two_host=two_host,
                           pid_trigger=pid_trigger,
                           tune=tune_map, floors=not no_floors, floor_s=floor_seconds, warmup_s=warmup,
                           sample_s=sample_every, port=port or None, record=record, bus=bus)
        from deploy.cli.progress import Steps

        try:
            with Steps(quiet) as progress:
                progress.step("soak: setting up")

                def echo(line: str) -> None:
                    if line.startswith("remanip run:"):  # the system starts: its own status lines from here on
                        progress.close()
                    print(line, flush=True)
                    if line.startswith("soak:"):
                        progress.step(line)

                rep = run_soak(opts, echo=echo)
        except RemanipError as e:
            fail(str(e))
        except KeyboardInterrupt:  # during a floor: the system's run itself stops cleanly on Ctrl-C
            typer.echo("soak: interrupted", err=True)
            raise typer.Exit(130) from None
        typer.echo(table(rep))
        if json_file is not None:
            json_file.parent.mkdir(parents=True, exist_ok=True)
            json_file.write_text(json.dumps(rep, indent=1, default=str))
            typer.echo(f"report: {json_file}")
        raise typer.Exit({True: 0, False: FAILED, None: NOT_CHECKED}[rep["passed"]])
