"""The ``remanip`` command line (typer). Each command is a thin shell over a deploy module.

User errors (a bad scenario, a bad argument) print one line ``error: ...`` and exit 2,
never a traceback.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from common.errors import RemanipError
from deploy.cli import switches


def _flag_type(self, ctx):  # a flag takes no value: show none (typer 0.29 shows "<bool>" for every flag)
    return None if getattr(self, "is_flag", False) else _display_type(self, ctx)


_display_type = typer.core.TyperOption.display_type_rich
typer.core.TyperOption.display_type_rich = _flag_type

app = typer.Typer(
    name="remanip",
    help="Reactive mobile manipulation: an XR4000 base carrying a Puma 560, run as a distributed system "
    "over Zenoh (rt_arm, base_host, sim_plant) with Rerun telemetry. Start with "
    "`remanip simulate --scenario paper --record runs/paper` (in-process, fast) or "
    "`remanip run --scenario paper --record runs/paper` (three processes over Zenoh).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are plain: "[s]", "[ms]" are units, not rich markup tags
)


def fail(msg: str, code: int = 2) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def load_scenario(name: str):
    from deploy.scenarios import resolve

    try:
        return resolve(name)
    except RemanipError as e:
        fail(str(e))


@app.callback()
def _root() -> None:
    """remanip command line."""


@app.command()
def scenarios() -> None:
    """List the shipped scenarios with their descriptions."""
    from deploy.scenarios import names, resolve

    for n in names():
        typer.echo(f"{n:10s} {resolve(n).description}")


@app.command()
def simulate(
    scenario: str = typer.Option("paper", "--scenario", "-s", help="Shipped scenario name or a TOML file."),
    seed: int | None = typer.Option(None, help="Noise seed (default: the scenario's)."),
    duration: float | None = typer.Option(None, help="Longest simulated time [s] (default: the scenario's)."),
    record: Path | None = typer.Option(None, help="Directory for telemetry.rrd and summary.json."),
    link_delay: float = typer.Option(0.0, "--link-delay", help="Emulated inter-host link delay [ms]."),
    link_jitter: float = typer.Option(0.0, "--link-jitter", help="Emulated uniform jitter [ms] on top of the delay."),
    link_loss: float = typer.Option(0.0, "--link-loss", help="Emulated loss probability on inter-host topics [0..1)."),
    compensation: bool | None = switches.COMPENSATION,
    feedforward: bool | None = switches.FEEDFORWARD,
    joint_ff: bool | None = switches.JOINT_FF,
    odom_blend: float | None = switches.ODOM_BLEND,
    heading: bool | None = switches.HEADING,
    landmarks: bool | None = switches.LANDMARKS,
    codec: bool = typer.Option(False, help="Round-trip every message through the wire codec."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    as_json: bool = typer.Option(False, "--json", help="Print the whole summary as JSON (as in summary.json) "
                                 "instead of the short table."),
) -> None:
    """Run a scenario in one process on a virtual clock (deterministic, faster than real time)."""
    import dataclasses

    from common.bus import Link
    from deploy.simulate import simulate as run_sim

    sc = load_scenario(scenario)
    if seed is not None:
        if seed < 0:
            fail("--seed must be >= 0")
        sc = dataclasses.replace(sc, seed=seed)
    try:
        sc = switches.apply(sc, compensation=compensation, feedforward=feedforward, joint_ff=joint_ff,
                            odom_blend=odom_blend, heading=heading, landmarks=landmarks)
    except RemanipError as e:
        fail(str(e))
    if duration is not None and not duration > 0:
        fail("--duration must be > 0 s")
    try:
        link = Link(link_delay / 1e3, link_jitter / 1e3, link_loss, seed=sc.seed)
    except RemanipError as e:
        fail(str(e))
    if record is not None:
        from deploy.telemetry.recording import RecordingError, make_run_dir

        try:
            make_run_dir(record)
        except RecordingError as e:
            fail(f"--record {e}")
    progress = None if quiet or not sys.stderr.isatty() else _progress_bar()
    try:
        res = run_sim(sc, duration=duration, record=record, link=link, codec=codec,
                      on_progress=progress.update if progress else None)
    except RemanipError as e:
        fail(str(e))
    finally:
        if progress:
            progress.close()
    typer.echo(f"{sc.name}: {'path completed' if res.completed else 'path NOT completed'} at t = {res.t_end:.2f} s "
               f"({res.realtime_factor:.1f}x real time)")
    if res.progress is not None:
        passed, detail = res.progress.verdict()
        typer.echo(f"progress: {({True: 'PASS', False: 'FAIL', None: 'not checked'})[passed]}: {detail}")
    if record is not None:
        from deploy.report.table import run_table

        typer.echo(json.dumps(res.summary, indent=2) if as_json else run_table(res.summary))
        typer.echo(f"recording: {record / 'telemetry.rrd'}   summary: {record / 'summary.json'}   "
                   f"figures: remanip report {record}")
    raise typer.Exit(0 if res.completed or sc.repeat else 1)


class _progress_bar:
    """A rich progress bar over simulated time."""

    def __init__(self) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self._p = Progress(TextColumn("simulating"), BarColumn(), TextColumn("{task.completed:.1f}/{task.total:.0f} s"),
                           TimeElapsedColumn(), transient=True)
        self._task = None
        self._p.start()

    def update(self, t: float, t_max: float) -> None:
        if self._task is None:
            self._task = self._p.add_task("sim", total=t_max)
        self._p.update(self._task, completed=t)

    def close(self) -> None:
        self._p.stop()


@app.command()
def report(run_dir: Path = typer.Argument(..., help="A directory written by `simulate --record` or `run --record`.")
           ) -> None:
    """Turn a recording into the paper's figures (PNG files beside it)."""
    if not (run_dir / "telemetry.rrd").exists():
        fail(f"{run_dir}: no telemetry.rrd here (record a run with --record {run_dir})")
    from deploy.report.figures import make_report

    try:
        files = make_report(run_dir)
    except RemanipError as e:
        fail(str(e))
    for f in files:
        typer.echo(str(f))


@app.command()
def urdf(
    out: Path = typer.Option(Path("xr4000_puma560.urdf"), "--out", "-o", help="File to write."),
    scenario: str = typer.Option("paper", "--scenario", "-s", help="Scenario whose base parameters (radius, arm "
                                 "mount) the URDF takes.  [default: paper]", show_default=False),
) -> None:
    """Write the robot's URDF (generated from common.puma560 and the scenario's base parameters; what the viewer
    shows, and what Pinocchio's URDF parser reads back as the same kinematics)."""
    from deploy.telemetry.urdf import write_urdf

    sc = load_scenario(scenario)
    try:
        typer.echo(str(write_urdf(out, sc.params.plant)))
    except OSError as e:
        fail(f"cannot write {out}: {e.strerror or e}")


@app.command()
def version() -> None:
    """Print the installed remanip version."""
    from importlib.metadata import version as v

    typer.echo(v("remanip"))


#: modules that add commands: each has ``register(app, fail=..., load_scenario=...)``
COMMAND_MODULES = ("deploy.cli.run", "deploy.cli.soak", "deploy.cli.fault", "deploy.cli.compare", "deploy.cli.topic",
                   "deploy.cli.robustness", "deploy.cli.sweep")


def _register_more() -> None:
    """Commands of the distributed system, soak and fault tools live in their own modules."""
    import importlib
    import importlib.util

    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is None:  # pragma: no cover - while a module is being written
            continue
        importlib.import_module(name).register(app, fail=fail, load_scenario=load_scenario)


_register_more()


def main() -> None:  # pragma: no cover - console entry
    app()
