"""``remanip replay DIR``: what a bus recording holds (``--info``), one node re-run on it (``--node``), or the
recording played back onto a live Zenoh bus (``--publish``); :mod:`deploy.bag`.

Exit codes: 0 done (``--node``: 0 divergences), 1 ``--node`` found divergences, 2 bad input (an unreadable,
truncated or foreign recording, another schema version, a node with no inputs in it, a bad option).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import typer

from common.errors import RemanipError


def register(app: typer.Typer, fail: Callable[..., None], load_scenario: Callable[[str], object]) -> None:
    """Add ``replay`` to ``app``."""

    @app.command()
    def replay(
        run_dir: Path = typer.Argument(..., help="A run directory holding bus.mcap (simulate/run --record), or "
                                       "the .mcap file itself."),
        node: str | None = typer.Option(None, "--node", help="Re-run this node (plant, arm or base) on its recorded "
                                        "inputs and compare its outputs with the recorded ones, message by message."),
        sets: list[str] | None = typer.Option(None, "--set", help="With --node: replay through a changed parameter, "
                                              "SECTION.FIELD=VALUE as in a scenario file, VALUE as JSON (e.g. "
                                              "arm.kp=[15000,16000,5300,1100,960,1100]); repeatable."),
        scenario: str | None = typer.Option(None, "--scenario", "-s", help="With --node: replay through this "
                                            "scenario (shipped name or TOML file) instead of the recorded one."),
        publish: bool = typer.Option(False, "--publish", help="Play the recording back onto a live Zenoh bus at "
                                     "its recorded pace, until its end or Ctrl-C."),
        rate: float = typer.Option(1.0, "--rate", help="With --publish: playback speed, x real time (2: twice as "
                                   "fast).  [default: 1]", show_default=False),
        port: int = typer.Option(7447, "--port", help="With --publish: first port of the loopback mesh to play onto "
                                 "(it takes the plant, arm, base places: PORT..PORT+2; the telemetry bridge and "
                                 "tools join as for a live run).  [default: 7447]", show_default=False),
        robot: str = typer.Option("xr4000", "--robot", help="With --publish: robot name in the key expressions "
                                  "remanip/<robot>/...  [default: xr4000]", show_default=False),
        info: bool = typer.Option(False, "--info", help="List the recording's topics with their message counts "
                                  "and senders (the default with neither --node nor --publish)."),
    ) -> None:
        """Replay a bus recording (DIR/bus.mcap): list it, re-run one node on it and check its outputs, or play it
        back onto a live bus. Exit: 0 done (--node: no divergence), 1 --node found divergences, 2 bad input."""
        from deploy.bag.read import open_bag

        if node is not None and publish:
            fail("--node and --publish are two different uses: give one")
        if (sets or scenario) and node is None:
            fail("--set and --scenario go with --node")
        if node is not None and node not in ("plant", "arm", "base"):
            fail(f"--node must be plant, arm or base, got {node!r}")
        if not rate > 0:
            fail(f"--rate must be > 0, got {rate:g}")
        if not 0 < port <= 65536 - 3:
            fail(f"--port must be in 1..65533, got {port}")
        try:
            bag = open_bag(run_dir, messages=not info and (node is not None or publish))
        except RemanipError as e:
            fail(str(e))
        if node is not None:
            from deploy.bag.replay import replay as run_replay
            from deploy.bag.replay import scenario_for

            try:
                sc, changed = scenario_for(bag, scenario, sets)
                res = run_replay(bag, node, sc, changed)
            except RemanipError as e:
                fail(str(e))
            for line in res.lines():
                typer.echo(line)
            raise typer.Exit(0 if res.divergences == 0 else 1)
        if publish:
            from deploy.bag.publish import PLACES, play
            from deploy.run import runfile

            if runfile.read(robot) is not None:  # a recorded plant's joint states must not reach a real arm
                fail(f"a run of robot {robot!r} is live (its run file {runfile.path_of(robot)}): stop it first, or "
                     "play the recording under another --robot")

            def announce() -> None:  # the tools that join a run find the player as they find a run
                runfile.write(robot, ["--port", str(port)], {n: port + k for k, n in enumerate(PLACES)},
                              bag.scenario.get("name", "paper"), "replay")

            try:
                out = play(bag, rate=rate, port=port, robot=robot, echo=lambda s: typer.echo(s, err=True),
                           on_open=announce)
            except RemanipError as e:
                fail(str(e))
            finally:
                runfile.remove(robot)
            typer.echo(out)
            raise typer.Exit(0)
        from deploy.bag.read import info_lines

        try:
            for line in info_lines(bag.path):
                typer.echo(line)
        except RemanipError as e:
            fail(str(e))
