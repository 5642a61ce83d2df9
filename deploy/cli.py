"""The ``remanip`` command line (typer). Each command is a thin shell over a deploy module."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="remanip",
    help="Reactive mobile manipulation: an XR4000 base carrying a Puma 560, run as a distributed system "
    "over Zenoh (rt_arm, base_host, sim_plant) with Rerun telemetry.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.command()
def version() -> None:
    """Print the installed remanip version."""
    from importlib.metadata import version as v

    typer.echo(v("remanip"))


def main() -> None:  # pragma: no cover - console entry
    app()
