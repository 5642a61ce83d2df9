"""The ``remanip`` command line (typer). Each command is a thin shell over a deploy module.

User errors (a bad scenario, a bad argument) print one line ``error: ...`` and exit 2,
never a traceback.
"""

from __future__ import annotations

import json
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
    record: Path | None = typer.Option(None, help="Directory for telemetry.rrd, summary.json and bus.mcap."),
    bus: bool = typer.Option(True, "--bus/--no-bus", help="With --record: also every message of the bus in "
                             "DIR/bus.mcap (remanip replay).  [default: --bus]", show_default=False),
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
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar on stderr (there is none when stderr "
                               "is not a terminal either)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of the text: the whole "
                                 "summary (as in summary.json, with --record), the run's end t_end and wall time "
                                 "wall_s [s], and the progress check's figures under \"progress\"."),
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
    from deploy.cli.progress import Steps

    try:
        with Steps(quiet) as progress:
            res = run_sim(sc, duration=duration, record=record, link=link, codec=codec,
                          on_progress=lambda t, t_max: progress.step(f"simulating {sc.name}", t, t_max), bus=bus)
    except RemanipError as e:
        fail(str(e))
    from deploy.report.table import outcome, progress_line, run_table

    if as_json:  # the abbreviations, the whole summary: for scripts
        out = dict(res.summary) if record is not None else {"scenario": sc.name, "seed": sc.seed,
                                                            "completed": res.completed, "t_completed": res.t_completed}
        out.update(t_end=res.t_end, wall_s=res.wall_s,
                   progress=res.progress.summary() if res.progress is not None else None)
        typer.echo(json.dumps(out, indent=2))
        raise typer.Exit(0 if res.completed or sc.repeat else 1)
    head = res.summary or {"scenario": sc.name, "seed": sc.seed, "completed": res.completed,
                           "t_completed": res.t_completed,
                           "s_final": res.progress.s_last if res.progress is not None else None}
    typer.echo(outcome(head, t_end=res.t_end, wall_s=res.wall_s))
    if res.progress is not None:
        typer.echo(progress_line(res.progress, peak=record is None))
    if record is not None:
        typer.echo(run_table(res.summary))
        typer.echo(f"recording: {record / 'telemetry.rrd'}   summary: {record / 'summary.json'}   "
                   f"figures: remanip report {record}" + (f"   bus: remanip replay {record}" if bus else ""))
    raise typer.Exit(0 if res.completed or sc.repeat else 1)


@app.command()
def report(run_dir: Path = typer.Argument(..., help="A directory written by `simulate --record` or `run --record`."),
           quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress line on stderr (there is none when "
                                      "stderr is not a terminal either)."),
           ) -> None:
    """Turn a recording into the paper's figures (PNG files beside it)."""
    if not (run_dir / "telemetry.rrd").exists():
        fail(f"{run_dir}: no telemetry.rrd here (record a run with --record {run_dir})")
    from deploy.cli.progress import Steps
    from deploy.report.figures import make_report

    try:
        with Steps(quiet) as progress:
            files = make_report(run_dir, on_step=progress.step)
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
                   "deploy.cli.sweep", "deploy.cli.replay")


def _register_more() -> None:
    """Commands of the distributed system, soak and fault tools live in their own modules."""
    import importlib
    import importlib.util

    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is None:  # pragma: no cover - while a module is being written
            continue
        importlib.import_module(name).register(app, fail=fail, load_scenario=load_scenario)


_register_more()


def first_sentence(text: str) -> str:
    """The first sentence of a help text, whole (to its first full stop that ends no "e.g."), on one line."""
    import re

    flat = " ".join(text.split())
    m = re.search(r"(?<!e\.g)(?<!i\.e)\.(\s|$)", flat)
    return flat[: m.start() + 1] if m else flat


#: command -> its line in ``remanip --help`` where the first sentence of its help is long (the rest: that sentence)
SHORT_HELP = {
    "urdf": "Write the robot's URDF (generated from the model the controllers use).",
    "plant": "Run the simulated robot (sim_plant) as its own process over Zenoh.",
    "arm": "Run the real-time arm controller (rt_arm, 1 kHz) as its own process over Zenoh.",
    "base": "Run the base controller (base_host, 2 Hz) as its own process over Zenoh.",
    "telemetry": "The bridge from the bus to Rerun, attached to a running system.",
    "run": "Run the distributed system: plant, arm and base as processes over Zenoh.",
    "soak": "Soak the running system and report latency, loss, CPU against this machine's floors.",
    "compare": "Run two controllers in-process on one seed and compare them: one table, one figure.",
    "top": "A live table of every node's loops: rates, lateness, execution time, overruns, drops.",
}


def _short_helps(app: typer.Typer, table: dict[str, str]) -> None:
    """Every command's line in ``remanip --help`` is its help's first sentence, whole: click cuts a text it makes
    short itself to the terminal's width ("Run a scenario in one process on a virtual clock..."), never a
    ``short_help`` given, which it wraps instead."""
    for info in app.registered_commands:
        text = info.help or (info.callback.__doc__ if info.callback else None)
        name = info.name or (info.callback.__name__ if info.callback else "")
        if text and not info.short_help:
            info.short_help = table.get(name) or first_sentence(text)
    for group in app.registered_groups:
        text = group.help or group.typer_instance.info.help
        if isinstance(text, str) and not group.short_help:
            group.short_help = first_sentence(text)
        _short_helps(group.typer_instance, {})  # its own commands' lines in `remanip <group> --help`


_short_helps(app, SHORT_HELP)


def main() -> None:  # pragma: no cover - console entry
    app()
