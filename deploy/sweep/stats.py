"""Each variant's distribution (median, p95, max over its seeds) of the sweep's figures, as a table.

A figure is any numeric key of ``summary.json`` (:func:`known_figures`). The default columns are the true and
estimated gripper errors and the completion time. p95 is numpy's linear-interpolation percentile. A figure a
run does not have (``t_completed`` of a run that did not complete) is left out of that variant's statistics;
the ``completed`` column says how many runs completed.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.errors import ScenarioError
from common.scenario import Scenario
from deploy.report.summary import summarise
from deploy.report.table import RUN_ROWS

#: (summary key, label, unit, scale) of the default columns
DEFAULT_COLUMNS: tuple[tuple[str, str, str, float], ...] = (
    ("gripper_error_rms", "true error, RMS", "mm", 1e3),
    ("gripper_error_max", "true error, max", "mm", 1e3),
    ("gripper_error_est_rms", "estimated error, RMS", "mm", 1e3),
    ("gripper_error_est_max", "estimated error, max", "mm", 1e3),
    ("t_completed", "completion time", "s", 1.0),
)
STATS = ("median", "p95", "max")


def known_figures(sc: Scenario) -> list[str]:
    """The keys of a summary.json (those of a summary of no data: every figure, as None)."""
    return [k for k in summarise({}, sc, 1.0) if k not in ("scenario", "seed")]


def column(key: str, known: Sequence[str]) -> tuple[str, str, str, float]:
    """(key, label, unit, scale) of a figure of the summary; ScenarioError if there is no such figure."""
    if key not in known:
        raise ScenarioError("--column", f"no figure {key!r} in a run's summary (known: {', '.join(known)})")
    for row in DEFAULT_COLUMNS:
        if row[0] == key:
            return row
    for label, k, unit, scale in RUN_ROWS:
        if k == key:
            return key, label, unit, scale
    if re.search(r"error_(max|rms|final)(_|$)", key):  # gripper_error_max_from_5s too
        return key, key, "mm", 1e3
    return key, key, "", 1.0


@dataclass
class VariantStats:
    """One variant's runs and, for each column, (median, p95, max) in the column's unit (None: no value)."""

    label: str
    runs: int
    failed: int
    completed: int
    stats: dict[str, tuple[float, float, float] | None]
    values: dict[str, list[float]]  #: each column's values, in the column's unit, in seed order

    def as_json(self) -> dict[str, Any]:
        return {"variant": self.label, "runs": self.runs, "failed": self.failed, "completed": self.completed,
                "stats": {k: dict(zip(STATS, v)) if v else None for k, v in self.stats.items()}}


def variant_stats(label: str, summaries: list[dict[str, Any] | None],
                  columns: Sequence[tuple[str, str, str, float]]) -> VariantStats:
    """``summaries``: one per run of the variant (None: the run failed or has not run)."""
    ok = [s for s in summaries if s is not None]
    stats: dict[str, tuple[float, float, float] | None] = {}
    values: dict[str, list[float]] = {}
    for key, _, _, scale in columns:
        v = [float(s[key]) * scale for s in ok if isinstance(s.get(key), (int, float))]
        values[key] = v
        stats[key] = (float(np.median(v)), float(np.percentile(v, 95)), float(np.max(v))) if v else None
    return VariantStats(label, len(summaries), len(summaries) - len(ok), sum(bool(s.get("completed")) for s in ok),
                        stats, values)


def header(columns: Sequence[tuple[str, str, str, float]]) -> list[str]:
    """The table's header: each figure's cell is its median / p95 / max over the variant's seeds."""
    return ["variant (median / p95 / max over the seeds)", "runs", "failed", "completed",
            *(f"{label} [{unit}]" if unit else label for _, label, unit, _ in columns)]


def number(x: float) -> str:
    """3 significant figures, trailing zeros kept (22.0, 0.200), and tenths from 100 up (111.5)."""
    if abs(x) >= 100:
        return f"{x:.1f}"
    return f"{x:#.3g}".rstrip(".")


def cells(v: VariantStats, columns: Sequence[tuple[str, str, str, float]]) -> list[str]:
    def triple(key: str) -> str:
        s = v.stats[key]
        return " / ".join(number(x) for x in s) if s else "-"
    return [v.label, str(v.runs), str(v.failed), str(v.completed), *(triple(k) for k, _, _, _ in columns)]


def markdown(variants: list[VariantStats], columns: Sequence[tuple[str, str, str, float]]) -> str:
    """The table as markdown (what ``remanip sweep --markdown`` prints)."""
    rows = [header(columns), ["---"] * (4 + len(columns)), *(cells(v, columns) for v in variants)]
    return "\n".join("| " + " | ".join(r) + " |" for r in rows)


def rich_table(variants: list[VariantStats], columns: Sequence[tuple[str, str, str, float]]):
    """The table for a terminal (rich)."""
    from rich.markup import escape
    from rich.table import Table

    t = Table()
    for i, h in enumerate(header(columns)):
        t.add_column(escape(h), justify="left" if i == 0 else "right")
    for v in variants:
        t.add_row(*(escape(c) for c in cells(v, columns)))
    return t

