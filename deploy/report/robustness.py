"""The robustness table (docs/experiment.md, "Beyond the paper: robustness, a world that is not the map"): a
world that is not the map, realistic sensors and an unknown start, the laser localisation on against off, over
several seeds, from the recordings.

Each row is a variant of the shipped ``tracking`` scenario (:data:`ROWS`); each run is ``remanip simulate`` of it
(in process, virtual clock) with a recording (run by ``remanip robustness``, deploy/cli/robustness.py), and its
figures come from that recording:

- the true gripper error e = |r_dg - r_g| (``metrics/gripper_error``): its max and RMS over the run, and over the
  run from ``SETTLED_S`` on (the unknown-start row: "then as nominal");
- ``map_mismatch_s`` (deploy.report.summary): how long the localisation distrusted the map;
- ``t_within_5mm``: the first time the published estimate (``state/base_est``) comes within 5 mm of the true base
  position (None: never, or no estimate; landmarks off has none).

:func:`verdicts` judges each row against its requirement (:data:`REQUIREMENTS`) over every seed; a requirement
whose figures are missing is "not checked", never a pass.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from common.obstacles import CircleObstacle, WallObstacle
from common.scenario import Scenario

#: [m] "unchanged", "as nominal": within the spread of nominal ``tracking``'s true error over seeds 1 to 6 (max 11.37
#: to 12.75 mm, RMS 1.648 to 1.993 mm; seed 4's max, seed 2's RMS; `remanip robustness --rows nominal --seeds 1-6`,
#: the same figures as before the localisation's consistency tests): a row is within it when its max and its RMS are
#: at most the spread's top
NOMINAL_MAX, NOMINAL_RMS = 0.01275, 0.001993
SETTLED_S = 5.0  #: [s] the unknown start: the estimate within 5 mm by then, and the error as nominal after it
WITHIN_M = 0.005  #: [m] "the estimate within 5 mm of the truth"
START_ERROR = (0.1414, 0.1414, 0.1)  #: [m, m, rad] 0.2 m (diagonal) and 0.1 rad off
START_SEARCH = (0.25, 0.15)  #: [m, rad] what the robot is told of its start: within this of its odometry
#: a mapped wall 1.4 m beyond the base's track (outside R_U of it: no field acts): with the disc it pins the pose
FAR_WALL = WallObstacle((-1.0, -2.0), (4.0, -2.0), 0.1)
POST_OFFSET = (0.25, 0.0)  #: [m] the unmapped post's centre from the landmark's (5 cm between their surfaces)


def _moved(d: float) -> Callable[[Scenario], Scenario]:
    def f(sc: Scenario) -> Scenario:
        o = sc.obstacles[0]
        return dataclasses.replace(sc, world_obstacles=(CircleObstacle((o.centre[0] + d, o.centre[1]), o.radius),))
    return f


def _post(sc: Scenario) -> Scenario:
    o = sc.obstacles[0]
    post = CircleObstacle((o.centre[0] + POST_OFFSET[0], o.centre[1] + POST_OFFSET[1]), o.radius)
    return dataclasses.replace(sc, world_obstacles=(o, post))


def _lost(with_wall: bool) -> Callable[[Scenario], Scenario]:
    def f(sc: Scenario) -> Scenario:
        if with_wall:
            sc = dataclasses.replace(sc, obstacles=sc.obstacles + (FAR_WALL,))
        sc = dataclasses.replace(sc, start_error=START_ERROR)
        return sc.with_params(localisation=dataclasses.replace(sc.params.localisation, start_search=START_SEARCH))
    return f


class Row(NamedTuple):
    key: str
    label: str
    scenario: str  #: the shipped scenario it starts from
    make: Callable[[Scenario], Scenario]


#: the rows of the issue's "done when", in its order
ROWS: tuple[Row, ...] = (
    Row("nominal", "nominal `tracking`", "tracking", lambda sc: sc),
    Row("realistic", "`tracking-realistic`", "tracking-realistic", lambda sc: sc),
    Row("off3", "landmark 3 cm off its mapped place", "tracking", _moved(0.03)),
    Row("off10", "landmark 10 cm off its mapped place", "tracking", _moved(0.10)),
    Row("post", "unmapped post beside the landmark", "tracking", _post),
    Row("start", "start 0.2 m / 0.1 rad off, map: disc + far wall", "tracking", _lost(True)),
    Row("start1", "start 0.2 m / 0.1 rad off, map: the disc alone", "tracking", _lost(False)),
)
#: each row's requirement (landmarks on), in words
REQUIREMENTS = {
    "nominal": f"unchanged: within the spread of seeds 1-6 (max <= {NOMINAL_MAX * 1e3:.2f} mm, "
               f"RMS <= {NOMINAL_RMS * 1e3:.3f} mm)",
    "realistic": "max <= 15 mm, RMS <= 3 mm",
    "off3": "RMS <= 1.05 x landmarks off; map_mismatch raised",
    "off10": "RMS <= 1.05 x landmarks off; map_mismatch raised",
    "post": "max <= 15 mm",
    "start": f"estimate within 5 mm by 5 s; from 5 s as nominal: within its spread (max <= {NOMINAL_MAX * 1e3:.2f} "
             f"mm, RMS <= {NOMINAL_RMS * 1e3:.3f} mm)",
    "start1": "(one point landmark cannot pin the heading: expected not met; shown for what the robot does)",
}


def scenario_of(row: Row, seed: int, landmarks: bool) -> Scenario:
    """The scenario of one run: the row's variant, this seed, the landmarks on or off."""
    from deploy.scenarios import resolve

    sc = dataclasses.replace(row.make(resolve(row.scenario)), seed=seed)
    return sc.with_params(localisation=dataclasses.replace(sc.params.localisation, landmarks=landmarks))


def figures(data: dict[str, tuple[np.ndarray, np.ndarray]], sc: Scenario) -> dict[str, Any]:
    """The figures of one run (module docstring) from its recording's entities."""
    from deploy.report.summary import map_mismatch_s

    out: dict[str, Any] = {"max": None, "rms": None, "max_settled": None, "rms_settled": None,
                           "map_mismatch_s": map_mismatch_s(data, sc), "t_within_5mm": None}
    got = data.get("metrics/gripper_error")
    if got is not None and len(got[0]):
        t, e = got[0], got[1][:, 0]
        out["max"], out["rms"] = float(e.max()), float(np.sqrt(np.mean(e**2)))
        late = t >= t[0] + SETTLED_S
        if late.any():
            out["max_settled"], out["rms_settled"] = float(e[late].max()), float(np.sqrt(np.mean(e[late] ** 2)))
    est, truth = data.get("state/base_est"), data.get("state/base")
    if est is not None and truth is not None and len(est[0]) and len(truth[0]) > 1:
        te, v = est
        tb, b = truth
        err = np.hypot(v[:, 0] - np.interp(te, tb, b[:, 0]), v[:, 1] - np.interp(te, tb, b[:, 1]))
        ok = np.flatnonzero(err <= WITHIN_M)
        out["t_within_5mm"] = float(te[ok[0]] - tb[0]) if len(ok) else None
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
        elif key in ("realistic",):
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




