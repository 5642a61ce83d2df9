"""``remanip sweep``: many in-process runs (seeds x scenario overrides) on local processes or a Dask cluster, into
one directory, with each variant's distributions (deploy/sweep)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from common.errors import RemanipError
from deploy.sweep import default_workers

INTERRUPTED = 130  #: exit status after Ctrl-C (the shell's 128 + SIGINT)
DEFAULT_COLUMNS_HELP = ("gripper_error_rms, gripper_error_max, gripper_error_est_rms, gripper_error_est_max, "
                        "t_completed")


def register(app: typer.Typer, fail, load_scenario) -> None:
    @app.command()
    def sweep(
        scenario: list[str] | None = typer.Option(
            None, "--scenario", "-s", metavar="NAME", show_default=False,
            help="A shipped scenario name or a TOML file; give it more than once to sweep several, each its own "
            "variant (default: paper). Not with --plan."),
        plan_name: str | None = typer.Option(
            None, "--plan", metavar="PLAN", show_default=False,
            help="Sweep a plan's named variants instead of --scenario: a shipped plan (robustness: the "
            "robustness table of docs/experiment.md, deploy/scenarios/plans/) or a plan TOML file, each variant a "
            "name, a scenario and its own overrides; the plan may give the seeds, --set options crossed with every "
            "variant, and the table (default: none)."),
        seeds: str | None = typer.Option(
            None, "--seeds", metavar="SEEDS", show_default=False,
            help="The noise seeds, integers >= 0: A-B is A to B inclusive; ranges and single seeds joined by "
            "commas, e.g. 1-100 or 1-5,9. Every variant runs every seed.  [default: the plan's seeds, else 1-10]"),
        set_: list[str] | None = typer.Option(
            None, "--set", metavar="KEY=V1,V2", show_default=False,
            help="KEY=V1,V2,...: a scenario key, dotted as in the TOML file (arm.feedforward, "
            "plant.odom_noise_pos, duration, start.base, obstacles.0.radius), and its values in TOML syntax (true, "
            "0.2, [0.1, 0.0, 0.0]; commas inside brackets belong to the value). Repeatable: the runs are the "
            "product of every --set and the seeds. Checked by the scenario's own rules before any run (default: none, "
            "the scenario as its file has it)."),
        workers: int | None = typer.Option(
            None, "--workers", "-j", metavar="N", show_default=False,
            help="Local worker processes: at most this many runs at a time, each in a process of its own "
            f"(default: the cores, {default_workers()} here)."),
        scheduler: str | None = typer.Option(
            None, "--scheduler", metavar="ADDRESS", show_default=False,
            help="Run on a Dask distributed cluster instead of local processes: the scheduler's address, "
            "tcp://HOST:PORT (README, \"Sweeps\"; needs the dask extra). Not with --workers."),
        out: Path = typer.Option(
            ..., "--out", "-o", metavar="DIR", show_default=False,
            help="The sweep's directory: runs/<id>/summary.json and run.json, results.csv (one row a run), "
            "sweep.json (each variant's statistics), sweep.png. An existing one is resumed: a run whose "
            "summary.json is there is skipped, a failed run is tried again."),
        record: bool = typer.Option(
            False, "--record",
            help="Keep each run's recording too (runs/<id>/telemetry.rrd, about 5.5 MB a paper run, and "
            "scenario.json: remanip report DIR/runs/<id>; default: off, the summaries only)."),
        column: list[str] | None = typer.Option(
            None, "--column", metavar="KEY", show_default=False,
            help="A figure of summary.json for the table and the figure, in its unit (errors in mm, times in s); "
            f"repeatable (default: {DEFAULT_COLUMNS_HELP})."),
        table: str | None = typer.Option(
            None, "--table", metavar="TABLE", show_default=False,
            help="The table printed: variants (each variant's median / p95 / max of the --column figures) or "
            "robustness (the robustness table of docs/experiment.md from results.csv: --plan robustness's rows, "
            "landmarks on and off, each row's requirement and verdict).  [default: the plan's table, else "
            "variants]"),
        markdown: bool = typer.Option(
            False, "--markdown",
            help="Print only the table, as markdown, on stdout (the rest goes to stderr): the blocks "
            "docs/experiment.md holds (default: off, a table for the terminal)."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress on stderr (failures are still "
                                   "listed at the end; default: off, a bar on a terminal, else a line a run)."),
    ) -> None:
        """Run a scenario (or a plan's variants) over many seeds and parameter values, in process, each run in a
        worker process of its own (local, or on a Dask cluster), into one directory; print each variant's median,
        p95 and max of the gripper errors and the completion time (or the table --table names). A failed run is
        recorded in runs/<id>/run.json and the sweep goes on; Ctrl-C leaves DIR consistent, and the same command
        resumes it. Exit status: 0 every run has a
        summary, 1 some failed, 2 a usage error, 130 interrupted."""
        from deploy.sweep import backends, plan, stats
        from deploy.sweep.engine import run_sweep, timing_line
        from deploy.sweep.store import SweepDir
        from deploy.telemetry.recording import RecordingError, make_run_dir

        if plan_name is not None and scenario:
            fail("give --plan or --scenario, not both (a plan names its variants' scenarios)")
        try:
            the_plan = plan.load_plan(plan_name) if plan_name is not None else None
            seed_list = (plan.parse_seeds(seeds) if seeds is not None
                         else (the_plan.seeds if the_plan and the_plan.seeds else plan.parse_seeds("1-10")))
            overrides = [plan.parse_set(s) for s in set_ or []]
        except RemanipError as e:
            fail(str(e))
        table = table or (the_plan.table if the_plan and the_plan.table else "variants")
        if table not in TABLES:
            fail(f"--table: no table {table!r} (known: {', '.join(TABLES)})")
        try:
            if the_plan is not None:
                variants = list(the_plan.variants)
                runs = plan.plan_variants(variants, seed_list, [*the_plan.overrides, *overrides], record=record)
                first = variants[0].scenario
            else:
                scenarios = [load_scenario(s) for s in scenario or ["paper"]]
                runs = plan.plan(scenarios, seed_list, overrides, record=record)
                first = scenarios[0]
            known = stats.known_figures(first)
            columns = [stats.column(c, known) for c in column] if column else list(stats.DEFAULT_COLUMNS)
            if table == "robustness":
                _robustness_results([{"variant": r.variant_name, "run_id": r.run_id, "seed": r.seed,
                                      **{k: plan.parse_value(v) for k, v in r.fixed + r.setting}} for r in runs])
        except RemanipError as e:
            fail(str(e))
        if workers is not None and scheduler is not None:
            fail("give --workers or --scheduler, not both (the cluster's workers are its own)")
        if workers is not None and workers < 1:
            fail(f"--workers must be >= 1, got {workers}")
        try:
            backend = backends.DaskCluster(scheduler) if scheduler else backends.LocalPool(workers)
        except RemanipError as e:
            fail(str(e))
        try:
            make_run_dir(out)
        except RecordingError as e:
            fail(f"--out {e}")

        progress = None if quiet else _Progress(backend.name, sys.stderr.isatty())
        try:
            res = run_sweep(runs, SweepDir(out), backend, columns,
                            on_start=progress.start if progress else None,
                            on_result=progress.result if progress else None)
        except backends.BackendError as e:
            fail(str(e))
        finally:
            if progress:
                progress.close()

        err = typer.get_text_stream("stderr")
        if table == "robustness":
            from deploy.report import robustness as rb
            from deploy.sweep.store import read_results

            try:
                results = _robustness_results(read_results(res.files["results"]))
            except RemanipError as e:
                fail(str(e))
            typer.echo(rb.markdown(results))
            if not markdown:
                typer.echo(rb.ratio_lines(results))
        elif markdown:
            typer.echo(stats.markdown(res.variants, columns))
        else:
            from rich.console import Console

            Console(width=None if sys.stdout.isatty() else 240).print(stats.rich_table(res.variants, columns))
        note = (lambda m: typer.echo(m, err=True)) if markdown else typer.echo
        for spec, error in res.failed:
            err.write(f"failed: {spec.run_id}: {error} (traceback: {out / 'runs' / spec.run_id / 'run.json'})\n")
        rate = f", {res.ran / res.wall_s * 60:.1f} runs/min" if res.ran and res.wall_s > 0 else ""
        note(f"{len(runs)} runs: {res.skipped} done before (skipped), {res.ran} ran now ({len(res.failed)} failed) "
             f"in {res.wall_s:.1f} s{rate}")
        if (line := timing_line(res)) is not None:
            note(line)
        note(f"results: {res.files['results']}  statistics: {res.files['sweep']}"
             + (f"  figure: {res.files['figure']}" if "figure" in res.files else ""))
        if res.interrupted:
            err.write(f"interrupted: the runs done are in {out}; the same command resumes the sweep\n")
            raise typer.Exit(INTERRUPTED)
        raise typer.Exit(1 if res.failed else 0)


#: the tables --table prints
TABLES = ("variants", "robustness")


def _robustness_results(rows: list[dict]) -> list[dict]:
    """The robustness table's results of results.csv's rows (ScenarioError: not a sweep of its rows)."""
    from deploy.report import robustness as rb

    return rb.results_of(rows)


class _Progress:
    """Runs done, failed and the ETA on stderr: a rich bar on a terminal, else a line a run."""

    def __init__(self, where: str, tty: bool) -> None:
        self.where, self.tty = where, tty
        self.total = self.done = self.failed = 0
        self._bar = self._task = None

    def start(self, planned: int, todo: int) -> None:
        self.total = todo
        typer.echo(f"sweep: {planned} runs, {planned - todo} done before, {todo} to run on {self.where}", err=True)
        if self.tty and todo:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(TextColumn("runs"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("failed {task.fields[failed]}"), TimeElapsedColumn(),
                                 TextColumn("ETA"), TimeRemainingColumn(), console=Console(stderr=True),
                                 transient=True)
            self._task = self._bar.add_task("sweep", total=todo, failed=0)
            self._bar.start()

    def result(self, spec, outcome) -> None:
        self.done += 1
        self.failed += not outcome.ok
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done, failed=self.failed)
        else:
            state = "ok" if outcome.ok else f"FAILED: {outcome.error}"
            typer.echo(f"[{self.done}/{self.total}] {spec.run_id}: {state}", err=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
