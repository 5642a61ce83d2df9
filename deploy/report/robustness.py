"""The robustness table (docs/experiment.md, "Beyond the paper: robustness, a world that is not the map"): a
world that is not the map, realistic sensors and an unknown start, the laser localisation on against off, over
several seeds.

Each row is a variant of the shipped plan deploy/scenarios/plans/robustness.toml (the variant's name is the row's
key, :data:`ROWS`), run with ``localisation.landmarks`` true and false over the seeds by ``remanip sweep --plan
robustness``; the table is made from that sweep's results.csv (:func:`results_of`, ``--table robustness``). A run's
figures are those of its summary.json (deploy.report.summary), from its recording:

- the true gripper error e = |r_dg - r_g| (``metrics/gripper_error``): its max and RMS over the run
  (``gripper_error_max``, ``gripper_error_rms``), and from t = 5 s on (``gripper_error_max_from_5s``,
  ``gripper_error_rms_from_5s``: the unknown-start row's "then as nominal");
- ``map_mismatch_s``: how long the localisation distrusted the map;
- ``t_pose_est_within_5mm``: the first time the published estimate (``state/base_est``) comes within 5 mm of the
  true base position (None: never, or no estimate; landmarks off has none).

:func:`verdicts` judges each row against its requirement (:data:`REQUIREMENTS`) over every seed; a requirement
whose figures are missing is "not checked", never a pass.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from typing import Any, NamedTuple

from common.errors import ScenarioError
from deploy.report.summary import SETTLED_S

#: [m] "unchanged", "as nominal": within the spread of nominal ``tracking``'s true error over seeds 1 to 6 (max 11.37
#: to 12.75 mm, RMS 1.648 to 1.993 mm; seed 4's max, seed 2's RMS; `remanip sweep --plan robustness --seeds 1-6`'s
#: nominal row, the same figures as before the localisation's consistency tests): a row is within it when its max
#: and its RMS are at most the spread's top
NOMINAL_MAX, NOMINAL_RMS = 0.01275, 0.001993


class Row(NamedTuple):
    key: str  #: the plan's variant name
    label: str


#: the rows of the issue's "done when", in its order (their variants: deploy/scenarios/plans/robustness.toml)
ROWS: tuple[Row, ...] = (
    Row("nominal", "nominal `tracking`"),
    Row("realistic", "`tracking-realistic`"),
    Row("room", "`tracking-realistic` in a room: disc + far wall, mapped"),
    Row("off3", "landmark 3 cm off its mapped place"),
    Row("off10", "landmark 10 cm off its mapped place"),
    Row("post", "unmapped post beside the landmark"),
    Row("start", "start 0.2 m / 0.1 rad off, map: disc + far wall"),
    Row("start1", "start 0.2 m / 0.1 rad off, map: the disc alone"),
)
#: each row's requirement (landmarks on), in words
REQUIREMENTS = {
    "nominal": f"unchanged: within the spread of seeds 1-6 (max <= {NOMINAL_MAX * 1e3:.2f} mm, "
               f"RMS <= {NOMINAL_RMS * 1e3:.3f} mm)",
    "realistic": "max <= 15 mm, RMS <= 3 mm",
    "room": "(beyond the issue) as `tracking-realistic`: max <= 15 mm, RMS <= 3 mm",
    "off3": "RMS <= 1.05 x landmarks off; map_mismatch raised",
    "off10": "RMS <= 1.05 x landmarks off; map_mismatch raised",
    "post": "max <= 15 mm",
    "start": f"estimate within 5 mm by 5 s; from 5 s as nominal: within its spread (max <= {NOMINAL_MAX * 1e3:.2f} "
             f"mm, RMS <= {NOMINAL_RMS * 1e3:.3f} mm)",
    "start1": "(one point landmark cannot pin the heading: expected not met; shown for what the robot does)",
}
#: a result's figure: the summary.json figure (a results.csv column) it is
FIGURES = {"max": "gripper_error_max", "rms": "gripper_error_rms", "max_settled": "gripper_error_max_from_5s",
           "rms_settled": "gripper_error_rms_from_5s", "map_mismatch_s": "map_mismatch_s",
           "t_within_5mm": "t_pose_est_within_5mm"}
LANDMARKS = "localisation.landmarks"  #: the override that makes each row's two halves


def results_of(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """A result a run (row, seed, landmarks, and :data:`FIGURES`) from the rows of a sweep's results.csv
    (deploy.sweep.store.read_results); a failed run is a result with no figures (its row: "not checked").
    ScenarioError when the sweep is not one of this table (a variant that is no row, no landmarks override)."""
    keys = {r.key for r in ROWS}
    out = []
    for r in rows:
        if r.get("variant") not in keys:
            raise ScenarioError("--table robustness", f"the sweep's variant {r.get('variant')!r} is not a row of the "
                                f"robustness table (rows: {', '.join(sorted(keys))}; --plan robustness)")
        lm = r.get(LANDMARKS)
        if not isinstance(lm, bool):
            raise ScenarioError("--table robustness", f"run {r.get('run_id')}: no {LANDMARKS} true or false among "
                                f"its overrides (--set {LANDMARKS}=true,false)")
        ok = r.get("status") == "ok"
        out.append({"row": r["variant"], "seed": r["seed"], "landmarks": lm,
                    **{k: r.get(col) if ok else None for k, col in FIGURES.items()}})
    return out


def _all(vals: list[Any], test: Callable[[Any], bool]) -> bool | None:
    if not vals or any(v is None for v in vals):
        return None
    return all(test(v) for v in vals)


def verdicts(results: list[dict[str, Any]]) -> dict[str, bool | None]:
    """Per row: True met in every seed, False not met in some seed, None not checked (figures missing)."""
    by: dict[tuple[str, bool], dict[int, dict[str, Any]]] = {}
    for r in results:
        by.setdefault((r["row"], r["landmarks"]), {})[r["seed"]] = r
    out: dict[str, bool | None] = {}
    for key in {r["row"] for r in results}:
        on = list(by.get((key, True), {}).values())
        off = by.get((key, False), {})
        if key == "nominal":
            out[key] = _and(_all([r["max"] for r in on], lambda v: v <= NOMINAL_MAX),
                            _all([r["rms"] for r in on], lambda v: v <= NOMINAL_RMS))
        elif key in ("realistic", "room"):
            out[key] = _and(_all([r["max"] for r in on], lambda v: v <= 0.015),
                            _all([r["rms"] for r in on], lambda v: v <= 0.003))
        elif key in ("off3", "off10"):
            pairs = [(r["rms"], off.get(r["seed"], {}).get("rms")) for r in on]
            ratio = [None if a is None or b is None else a / b for a, b in pairs]
            out[key] = _and(_all(ratio, lambda v: v <= 1.05), _all([r["map_mismatch_s"] for r in on], lambda v: v > 0))
        elif key == "post":
            out[key] = _all([r["max"] for r in on], lambda v: v <= 0.015)
        elif key in ("start", "start1"):
            # never within 5 mm (or no estimate at all) is a figure: not met, not "not checked"
            t5 = [math.inf if r["t_within_5mm"] is None else r["t_within_5mm"] for r in on]
            out[key] = _and(_all(t5, lambda v: v <= SETTLED_S),
                            _and(_all([r["max_settled"] for r in on], lambda v: v <= NOMINAL_MAX),
                                 _all([r["rms_settled"] for r in on], lambda v: v <= NOMINAL_RMS)))
    return out


def _and(a: bool | None, b: bool | None) -> bool | None:
    if a is False or b is False:
        return False
    if a is None or b is None:
        return None
    return True


def _spread(vals: list[float | None], scale: float = 1e3, fmt: str = "{:.1f}") -> str:
    v = [x for x in vals if x is not None]
    if not v:
        return "-"
    missing = len(vals) - len(v)
    s = " / ".join(fmt.format(x * scale) for x in (min(v), statistics.median(v), max(v)))
    return s + (f" ({missing} none)" if missing else "")


VERDICT = {True: "met", False: "NOT met", None: "not checked"}


def markdown(results: list[dict[str, Any]]) -> str:
    """The table: one line per row and landmarks on / off; figures as min / median / max over the seeds."""
    v = verdicts(results)
    seeds = sorted({r["seed"] for r in results})
    lines = [f"Seeds {', '.join(map(str, seeds))}; figures are min / median / max over the seeds.", "",
             "| row | landmarks | true error max [mm] | true error RMS [mm] | from 5 s: max / RMS, median [mm] "
             "| map_mismatch [s] | estimate within 5 mm at [s] | requirement (landmarks on) | verdict |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in ROWS:
        for lm in (True, False):
            rs = sorted((r for r in results if r["row"] == row.key and r["landmarks"] == lm), key=lambda r: r["seed"])
            if not rs:
                continue
            ms = [r["max_settled"] for r in rs if r["max_settled"] is not None]
            rms_s = [r["rms_settled"] for r in rs if r["rms_settled"] is not None]
            settled = (f"{statistics.median(ms) * 1e3:.1f} / {statistics.median(rms_s) * 1e3:.2f}"
                       if ms and rms_s else "-")
            mm = [r["map_mismatch_s"] for r in rs]
            unknown_start = row.key.startswith("start")
            req = REQUIREMENTS[row.key] if lm else ""
            verdict = VERDICT[v.get(row.key)] if lm else ""
            lines.append(f"| {row.label} | {'on' if lm else 'off'} | {_spread([r['max'] for r in rs])} | "
                         f"{_spread([r['rms'] for r in rs], fmt='{:.2f}')} | {settled} | "
                         f"{_spread(mm, scale=1.0, fmt='{:.0f}') if lm else '-'} | "
                         f"{_spread([r['t_within_5mm'] for r in rs], scale=1.0) if lm and unknown_start else '-'} | "
                         f"{req} | {verdict} |")
    return "\n".join(lines)


def ratio_lines(results: list[dict[str, Any]]) -> str:
    """Per seed, landmarks-on RMS over landmarks-off RMS for the moved-landmark rows."""
    out = []
    for key in ("off3", "off10"):
        on = {r["seed"]: r for r in results if r["row"] == key and r["landmarks"]}
        off = {r["seed"]: r for r in results if r["row"] == key and not r["landmarks"]}
        parts = []
        for s in sorted(on):
            a, b = on[s]["rms"], off.get(s, {}).get("rms")
            parts.append(f"{s}: {a / b:.3f}" if a is not None and b else f"{s}: not checked")
        if parts:
            out.append(f"- {key}: RMS on / off per seed: " + ", ".join(parts))
    return "\n".join(out)




