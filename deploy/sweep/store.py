"""A sweep's directory::

    DIR/runs/<run id>/summary.json   the run's summary (deploy.report.summary), only if it succeeded
    DIR/runs/<run id>/run.json       seed, overrides, status, error, host, timing [s]
    DIR/runs/<run id>/telemetry.rrd  and scenario.json: with --record
    DIR/results.csv                  one row a run: id, status, variant, scenario, seed, each override, every figure
    DIR/sweep.json                   the plan and each variant's statistics
    DIR/sweep.png                    each variant's runs, a strip and box plot per figure

A run's directory appears whole or not at all: it is written under ``runs/.tmp-*`` and renamed into place
(one ``rename``), so an interrupted sweep leaves no half-written run; leftovers of ``.tmp-*`` are removed at the
next start. Every file at DIR's top is written beside itself and renamed over the old one. A run counts as done
when its summary.json exists: a rerun into the same DIR skips it (a failed run is tried again).
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path
from typing import Any

from deploy.sweep.plan import RunSpec
from deploy.sweep.run import Outcome

SUMMARY, RUN, RESULTS = "summary.json", "run.json", "results.csv"
TMP = ".tmp-"
#: summary keys that are timing, not figures of the run (they differ between any two runs)
TIMING_KEYS = ("wall_s", "real_time_factor")


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``path`` by writing a file beside it and renaming it over ``path``."""
    tmp = path.with_name(f"{TMP}{path.name}.{os.getpid()}")
    if isinstance(data, str):
        tmp.write_text(data, encoding="utf-8")
    else:
        tmp.write_bytes(data)
    os.replace(tmp, path)


class SweepDir:
    """The files of one sweep directory."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.runs = self.root / "runs"

    def prepare(self) -> None:
        """Create DIR/runs and remove what an interrupted sweep left half-written."""
        self.runs.mkdir(parents=True, exist_ok=True)
        for p in list(self.runs.glob(f"{TMP}*")) + list(self.root.glob(f"{TMP}*")):
            shutil.rmtree(p) if p.is_dir() else p.unlink()

    def run_dir(self, spec: RunSpec) -> Path:
        return self.runs / spec.run_id

    def done(self, spec: RunSpec) -> bool:
        return (self.run_dir(spec) / SUMMARY).is_file()

    def summary(self, spec: RunSpec) -> dict[str, Any] | None:
        p = self.run_dir(spec) / SUMMARY
        return json.loads(p.read_text(encoding="utf-8")) if p.is_file() else None

    def info(self, spec: RunSpec) -> dict[str, Any] | None:
        p = self.run_dir(spec) / RUN
        return json.loads(p.read_text(encoding="utf-8")) if p.is_file() else None

    def write(self, spec: RunSpec, out: Outcome, timing: dict[str, float]) -> None:
        """The run's directory, whole: built under runs/.tmp-<id> and renamed into place."""
        tmp = self.runs / f"{TMP}{spec.run_id}.{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        if out.ok and out.summary is not None:
            (tmp / SUMMARY).write_text(json.dumps(out.summary, indent=2) + "\n", encoding="utf-8")
        for name, data in out.files.items():
            (tmp / name).write_bytes(data)
        info = {"run_id": spec.run_id, "variant": spec.variant_name, "scenario": spec.scenario_name,
                "seed": spec.seed, "overrides": dict(spec.fixed + spec.setting),
                "status": "ok" if out.ok else "failed", "error": out.error, "traceback": out.detail,
                "host": out.host, "pid": out.pid,
                "timing": {k: round(v, 4) for k, v in {**out.timing, **timing}.items()}}
        (tmp / RUN).write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
        final = self.run_dir(spec)
        if final.exists():  # a failed run tried again: its old directory goes (no summary in it)
            shutil.rmtree(final)
        os.rename(tmp, final)

    def write_results(self, specs: list[RunSpec]) -> Path:
        """DIR/results.csv: one row for each run of ``specs`` that has a directory, in plan order."""
        keys = list(dict.fromkeys(k for s in specs for k, _ in s.fixed + s.setting))
        rows, figures = [], {}
        for spec in specs:
            info = self.info(spec)
            if info is None:
                continue
            summary = self.summary(spec) or {}
            figures.update(dict.fromkeys(k for k in summary if k not in ("scenario", "seed")))
            rows.append((spec, info, summary))
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["run_id", "status", "variant", "scenario", "seed", *keys, "error", *figures])
        for spec, info, summary in rows:
            setting = dict(spec.fixed + spec.setting)
            w.writerow([spec.run_id, "ok" if summary else "failed", spec.variant_name, spec.scenario_name, spec.seed,
                        *(setting.get(k, "") for k in keys), "" if summary else info.get("error") or "",
                        *(_cell(summary.get(f)) for f in figures)])
        p = self.root / RESULTS
        write_atomic(p, buf.getvalue())
        return p


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results.csv, each cell read back: a number, true / false, a list or null as JSON wrote it,
    an empty cell None, anything else (a run id, an override's text, an error) the text itself."""
    with open(path, newline="", encoding="utf-8") as f:
        return [{k: _value(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _value(cell: str) -> Any:
    if cell == "":
        return None
    try:
        return json.loads(cell)
    except ValueError:
        return cell


def _cell(v: Any) -> str:
    """A CSV cell: numbers at full precision, booleans true/false, lists as JSON, None empty."""
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    return json.dumps(v)
