"""``remanip compare``: paper mode against the tracking controller (or the compensation pair), one table and one
figure (deploy/report/compare.py)."""

from __future__ import annotations

from pathlib import Path

import typer

from common.errors import RemanipError
from deploy.cli import switches


def register(app: typer.Typer, fail, load_scenario) -> None:
    @app.command()
    def compare(
        baseline: str = typer.Option("paper", "--baseline", "-b", help="The first run: a shipped scenario name or "
                                     "a TOML file (default: paper, the paper's controller)."),
        scenario: str = typer.Option("tracking", "--scenario", "-s", help="The second run: a shipped scenario "
                                     "name or a TOML file (default: tracking); the switch flags below apply to it."),
        compensation_pair: bool = typer.Option(False, "--compensation-pair", help="Another comparison instead: "
                                               "the --baseline scenario with odometry compensation off and on."),
        out: Path = typer.Option(Path("runs/compare"), help="Directory for both recordings and the comparison."),
        duration: float | None = typer.Option(None, help="Longest simulated time [s] of each run (default: the "
                                              "scenario's)."),
        seed: int | None = typer.Option(None, help="Noise seed of both runs (default: the baseline's)."),
        compensation: bool | None = switches.COMPENSATION,
        feedforward: bool | None = switches.FEEDFORWARD,
        joint_ff: bool | None = switches.JOINT_FF,
        odom_blend: float | None = switches.ODOM_BLEND,
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress line on stderr (there is none when "
                                   "stderr is not a terminal either)."),
    ) -> None:
        """Run two controllers in-process on the same seed and compare them from their recordings: the arm's error
        estimate (the paper's Figure 7) and the true error, RMS and max, their 5 Hz lines, completion, clearance,
        the dead zone, the base paths. Default: paper mode against tracking. Writes OUT/comparison.json and
        OUT/comparison.png and prints the table."""
        import dataclasses

        from deploy.cli.progress import Steps
        from deploy.report.compare import compare as run_compare
        from deploy.report.compare import compensation_pair as pair
        from deploy.report.compare import table
        from deploy.telemetry.recording import RecordingError, make_run_dir

        if duration is not None and not duration > 0:
            fail("--duration must be > 0 s")
        if seed is not None and seed < 0:
            fail("--seed must be >= 0")
        try:
            make_run_dir(out)
        except RecordingError as e:
            fail(f"--out {e}")
        a = load_scenario(baseline)
        if seed is not None:
            a = dataclasses.replace(a, seed=seed)
        flags = dict(compensation=compensation, feedforward=feedforward, joint_ff=joint_ff,
                     odom_blend=odom_blend)
        if compensation_pair:
            if any(v is not None for v in flags.values()):
                fail("--compensation-pair sets the switches itself: give no switch flags with it")
            off, on = pair(a)
            with Steps(quiet) as progress:
                cmp = run_compare(off, on, out, duration, labels=("off", "on"), on_step=progress.step)
        else:
            try:
                b = switches.apply(load_scenario(scenario), **flags)
            except RemanipError as e:
                fail(str(e))
            labels = (a.name, b.name) if a.name != b.name else (f"{a.name}-a", f"{b.name}-b")
            with Steps(quiet) as progress:
                cmp = run_compare(a, b, out, duration, labels=labels, on_step=progress.step)
        typer.echo(table(cmp))
        typer.echo(f"comparison: {out / 'comparison.json'}  figure: {out / 'comparison.png'}")
