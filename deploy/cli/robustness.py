"""``remanip robustness``: the robustness table of docs/experiment.md (deploy/report/robustness.py)."""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import typer


def run_one(key: str, seed: int, landmarks: bool) -> dict[str, Any]:
    """Simulate one run with a recording (in a temporary directory) and return its figures."""
    from deploy.report import robustness as rb
    from deploy.simulate import simulate
    from deploy.telemetry.recording import read_all

    row = next(r for r in rb.ROWS if r.key == key)
    sc = rb.scenario_of(row, seed, landmarks)
    with tempfile.TemporaryDirectory(prefix="remanip-robustness-") as d:
        simulate(sc, record=Path(d))
        data = read_all(Path(d) / "telemetry.rrd")
    return {"row": key, "seed": seed, "landmarks": landmarks, **rb.figures(data, sc)}


def run_all(keys: Iterable[str], seeds: Iterable[int], jobs: int = 1,
            on_done: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Every (row, seed, landmarks on / off); ``jobs`` processes at once."""
    tasks = [(k, s, lm) for k in keys for lm in (True, False) for s in seeds]
    out: list[dict[str, Any]] = []
    if jobs <= 1:
        for task in tasks:
            out.append(run_one(*task))
            if on_done:
                on_done(out[-1])
        return out
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        for r in ex.map(run_one, *zip(*tasks, strict=True)):
            out.append(r)
            if on_done:
                on_done(r)
    return out


def register(app: typer.Typer, fail, load_scenario) -> None:
    @app.command()
    def robustness(
        seeds: str = typer.Option("1-5", "--seeds", help="Noise seeds of every row: a range A-B or a comma list "
                                  "(default: 1-5)."),
        rows: str = typer.Option("", "--rows", help="Comma list of row keys (nominal, realistic, off3, off10, post, "
                                 "start, start1; default: all)."),
        jobs: int = typer.Option(1, "--jobs", min=1, help="Runs at once, one process each (default: 1; the machine's "
                                 "cores at most, and run it under the heavy lock where that is shared)."),
        json_file: Path | None = typer.Option(None, "--json", help="Also write every run's figures here."),
        from_json: Path | None = typer.Option(None, "--from-json", help="Run nothing: print the table of the figures "
                                              "a previous --json wrote (docs/experiment.md's table is the committed "
                                              "docs/data/robustness.json printed this way)."),
        markdown: bool = typer.Option(False, "--markdown", help="Print only the markdown table (docs/experiment.md)."),
    ) -> None:
        """Run every row of the robustness table (the tracking scenario in a world that is not the map, with
        realistic sensors, from an unknown start; deploy/report/robustness.py) with the laser localisation on and
        off, over the seeds, in process with recordings, and print the true gripper error (max, RMS [mm]),
        map_mismatch [s] and when the estimate came within 5 mm of the truth [s], with each row's verdict (met /
        NOT met / not checked). About 8 s of CPU per run; 7 rows x 2 x 5 seeds = 70 runs."""
        from deploy.report import robustness as rb

        if from_json is not None:
            try:
                results = json.loads(from_json.read_text(encoding="utf-8"))
            except (OSError, ValueError) as e:
                fail(f"--from-json {from_json}: cannot read its figures: {e}")
            if not isinstance(results, list) or not all(isinstance(r, dict) and {"row", "seed", "landmarks"} <= set(r)
                                                        for r in results):
                fail(f"--from-json {from_json}: not a list of run figures as --json writes them")
            typer.echo(rb.markdown(results))
            if not markdown:
                typer.echo(rb.ratio_lines(results))
            return
        try:
            if "-" in seeds:
                a, b = (int(x) for x in seeds.split("-", 1))
                seed_list = list(range(a, b + 1))
            else:
                seed_list = [int(x) for x in seeds.split(",") if x.strip()]
        except ValueError:
            fail(f"--seeds must be a range A-B or a comma list of integers, got {seeds!r}")
        if not seed_list or any(s < 0 for s in seed_list):
            fail(f"--seeds must name at least one seed, each >= 0, got {seeds!r}")
        keys = [r.key for r in rb.ROWS]
        chosen = [k.strip() for k in rows.split(",") if k.strip()] or keys
        bad = [k for k in chosen if k not in keys]
        if bad:
            fail(f"--rows: unknown row {bad[0]!r} (known: {', '.join(keys)})")

        def progress(r: dict) -> None:
            if not markdown:
                typer.echo(f"  {r['row']} seed {r['seed']} landmarks {'on' if r['landmarks'] else 'off'}: "
                           f"max {r['max'] * 1e3 if r['max'] is not None else float('nan'):.1f} mm", err=True)

        results = run_all(chosen, seed_list, jobs, on_done=progress)
        if json_file is not None:
            json_file.parent.mkdir(parents=True, exist_ok=True)
            json_file.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
        typer.echo(rb.markdown(results))
        if not markdown:
            typer.echo(rb.ratio_lines(results))
