"""``remanip compare``: the odometry-compensation comparison (deploy/report/compare.py)."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer, fail, load_scenario) -> None:
    @app.command()
    def compare(
        scenario: str = typer.Option("paper", "--scenario", "-s", help="Shipped scenario name or a TOML file."),
        out: Path = typer.Option(Path("runs/compare"), help="Directory for both recordings and the comparison."),
        duration: float | None = typer.Option(None, help="Longest simulated time [s] (default: the scenario's)."),
    ) -> None:
        """Run a scenario in-process with and without odometry compensation (same seed) and compare them:
        RMS and max gripper error, the 5 Hz peak, the base paths. Writes OUT/comparison.json and .png."""
        from deploy.report.compare import compare as run_compare
        from deploy.telemetry.recording import RecordingError, make_run_dir

        if duration is not None and not duration > 0:
            fail("--duration must be > 0 s")
        try:
            make_run_dir(out)
        except RecordingError as e:
            fail(f"--out {e}")
        cmp = run_compare(load_scenario(scenario), out, duration)
        typer.echo(json.dumps(cmp, indent=2))
        typer.echo(f"comparison: {out / 'comparison.json'}  figure: {out / 'comparison.png'}")
