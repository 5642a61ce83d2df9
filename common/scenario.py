"""Scenarios: TOML files (tomllib) describing path, obstacles, start, parameters and run settings.

Layout of a file (every table optional except ``path``; defaults are the paper's)::

    name = "paper"            # defaults to the file stem
    description = "..."
    seed = 1                  # noise seed (int >= 0)
    duration = 120.0          # [s] longest run; a run also ends when s reaches 1
    repeat = false            # restart the path when done (closed paths: soak runs)

    [path]                    # type = "line" | "circle" | "sine" | "polyline" and that path's fields
    [[obstacles]]             # type = "circle" (centre, radius) | "wall" (a, b, thickness)
    [start]                   # base = [x, y, theta]; q = [6 joint angles] (optional: IK of the path start)
    [paper] [rates] [safety] [plant] [arm] [base] [localisation]   # fields of common.params, same names
    [world]                   # the world apart from the map (optional; default: the world is the map)
    start_error = [dx, dy, dtheta]   # [m, m, rad] the odometry's start (all the robot believes) minus the truth
    [[world.obstacles]]       # what the plant ray-casts and collides with, same syntax as [[obstacles]]

The top-level ``[[obstacles]]`` are the map the robot knows (its landmarks); ``[[world.obstacles]]`` the real
room. Without them the world is the map. The map's field-overlap rule applies to the map only: a world may hold
an unmapped post beside a landmark.

A bad file raises one :class:`~common.errors.ScenarioError` naming the field and the rule:
unknown key, wrong type or length, overlapping obstacle fields (R_U), path above the height
restriction, start out of reach or outside (R_min, R_max), base start inside an obstacle.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from common import paths
from common.errors import ParamError, ScenarioError
from common.frames import base_position
from common.obstacles import CircleObstacle, Obstacle, WallObstacle, pair_distance
from common.params import (
    ArmParams,
    BaseParams,
    LocalisationParams,
    PaperParams,
    Params,
    PlantParams,
    Rates,
    Safety,
)
from common.puma560 import REACH_MAX, REACH_MIN_CYL


@dataclass(frozen=True)
class Scenario:
    """A loaded, validated scenario."""

    name: str
    path: paths.Path
    obstacles: tuple[Obstacle, ...] = ()
    params: Params = field(default_factory=Params)
    base_start: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: [m, m, rad]
    q_start: tuple[float, ...] | None = None  #: [rad]; None: IK of the path start
    seed: int = 0
    duration: float = 120.0  #: [s]
    repeat: bool = False
    description: str = ""
    source: str = ""
    world_obstacles: tuple[Obstacle, ...] | None = None  #: ``[world] obstacles``; None: the world is the map
    start_error: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: [m, m, rad] ``[world] start_error``

    @property
    def world(self) -> tuple[Obstacle, ...]:
        """The obstacles of the real room (what the plant's laser sees and its base collides with)."""
        return self.obstacles if self.world_obstacles is None else self.world_obstacles

    @property
    def odom_start(self) -> tuple[float, float, float]:
        """[m, m, rad] the pose the odometry starts from: the true start plus ``start_error``."""
        return (self.base_start[0] + self.start_error[0], self.base_start[1] + self.start_error[1],
                self.base_start[2] + self.start_error[2])

    def with_params(self, **sections: Any) -> "Scenario":
        """A copy with parameter sections replaced, e.g. ``with_params(arm=ArmParams(...))``."""
        return dataclasses.replace(self, params=dataclasses.replace(self.params, **sections))


#: the parameter sections of a scenario file, by name
SECTIONS = {"paper": PaperParams, "rates": Rates, "safety": Safety, "plant": PlantParams, "arm": ArmParams,
             "base": BaseParams, "localisation": LocalisationParams}
_TOP = {"name", "description", "seed", "duration", "repeat", "path", "obstacles", "start", "world", *SECTIONS}
WORLD_KEYS = {"obstacles", "start_error"}  #: keys of ``[world]``
#: path types of a scenario file: type name -> (class, field -> kind)
PATH_TYPES: dict[str, tuple[type, dict[str, Any]]] = {
    "line": (paths.Line, {"start": (float, 3), "end": (float, 3)}),
    "circle": (paths.Circle, {"centre": (float, 3), "radius": float, "turns": float, "phase": float}),
    "sine": (paths.Sine, {"start": (float, 2), "amplitude": float, "wavelength": float, "length": float,
                          "height": float}),
    "polyline": (paths.Polyline, {"points": ((float, 3), 0)}),
}
#: obstacle types of a scenario file: type name -> (class, field -> kind)
OBSTACLE_TYPES: dict[str, tuple[type, dict[str, Any]]] = {
    "circle": (CircleObstacle, {"centre": (float, 2), "radius": float}),
    "wall": (WallObstacle, {"a": (float, 2), "b": (float, 2), "thickness": float}),
}


def _typed(where: str, value: Any, kind: Any, src: str) -> Any:
    """Check ``value`` against ``kind``: float, int, bool, str, or (kind, n) for a list of n (0: any n)."""
    if isinstance(kind, tuple):
        inner, n = kind
        if not isinstance(value, list):
            raise ScenarioError(where, f"must be a list, got {type(value).__name__}", src)
        if n and len(value) != n:
            raise ScenarioError(where, f"must have {n} values, got {len(value)}", src)
        return tuple(_typed(f"{where}[{i}]", v, inner, src) for i, v in enumerate(value))
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(where, f"must be a number, got {type(value).__name__} {value!r}", src)
        if not math.isfinite(value):
            raise ScenarioError(where, "must be finite", src)
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(where, f"must be an integer, got {type(value).__name__} {value!r}", src)
        return value
    if not isinstance(value, kind):
        raise ScenarioError(where, f"must be a {kind.__name__}, got {type(value).__name__} {value!r}", src)
    return value


def _known(where: str, table: Any, known: set[str] | dict[str, Any], src: str) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ScenarioError(where, f"must be a table, got {type(table).__name__}", src)
    for k in table:
        if k not in known:
            raise ScenarioError(f"{where}.{k}" if where else k, f"unknown key (known: {', '.join(sorted(known))})", src)
    return table


def _field_kind(tp: Any) -> Any:
    if tp in (float, int, bool, str):
        return tp
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple:
        return (args[0], 0 if len(args) == 2 and args[1] is Ellipsis else len(args))
    raise TypeError(f"unsupported parameter type {tp!r}")  # pragma: no cover - programming error


START_ERROR_MAX_M = 1.0  #: [m] largest ``[world] start_error`` offset (a start the robot is lost at is no scenario)
START_ERROR_MAX_RAD = 0.5  #: [rad] largest ``[world] start_error`` heading offset

#: keys that older files (a run directory's saved scenario) may hold and that no longer exist: accepted, ignored
RETIRED: dict[str, tuple[str, ...]] = {"plant": ("brake_gain",)}


def _section(name: str, cls: type, table: Any, src: str) -> Any:
    if isinstance(table, dict) and name in RETIRED:
        table = {k: v for k, v in table.items() if k not in RETIRED[name]}
    hints = typing.get_type_hints(cls)
    flds = {f.name: _field_kind(hints[f.name]) for f in dataclasses.fields(cls)}
    _known(name, table, flds, src)
    kw = {k: _typed(f"{name}.{k}", v, flds[k], src) for k, v in table.items()}
    try:
        return cls(**kw)
    except ParamError as e:
        raise ScenarioError(name, str(e), src) from None


def _build(where: str, table: Any, kinds: dict[str, tuple[type, dict[str, Any]]], src: str) -> Any:
    if not isinstance(table, dict):
        raise ScenarioError(where, f"must be a table, got {type(table).__name__}", src)
    t = table.get("type")
    if t not in kinds:
        raise ScenarioError(f"{where}.type", f"must be one of {', '.join(kinds)}, got {t!r}", src)
    cls, spec = kinds[t]
    _known(where, table, {"type", *spec}, src)
    kw = {k: _typed(f"{where}.{k}", v, spec[k], src) for k, v in table.items() if k != "type"}
    try:
        return cls(**kw)
    except (ParamError, TypeError) as e:
        raise ScenarioError(where, str(e), src) from None


def _obstacles(where: str, raw: Any, src: str) -> tuple[Obstacle, ...]:
    if not isinstance(raw, list):
        raise ScenarioError(where, f"must be an array of tables ([[{where}]])", src)
    return tuple(_build(f"{where}[{i}]", o, OBSTACLE_TYPES, src) for i, o in enumerate(raw))


def from_dict(d: dict[str, Any], name: str = "scenario", src: str = "") -> Scenario:
    """Build and validate a scenario from a parsed TOML mapping."""
    _known("", d, _TOP, src)
    if "path" not in d:
        raise ScenarioError("path", "is required", src)
    path = _build("path", d["path"], PATH_TYPES, src)
    obstacles = _obstacles("obstacles", d.get("obstacles", []), src)
    world = _known("world", d.get("world", {}), WORLD_KEYS, src)
    world_obstacles = _obstacles("world.obstacles", world["obstacles"], src) if "obstacles" in world else None
    start_error = _typed("world.start_error", world.get("start_error", [0.0, 0.0, 0.0]), (float, 3), src)
    params = Params(**{k: _section(k, cls, d[k], src) for k, cls in SECTIONS.items() if k in d})
    start = _known("start", d.get("start", {}), {"base", "q"}, src)
    base_start = _typed("start.base", start.get("base", [0.0, 0.0, 0.0]), (float, 3), src)
    q_start = _typed("start.q", start["q"], (float, 6), src) if "q" in start else None
    sc = Scenario(
        name=_typed("name", d.get("name", name), str, src),
        description=_typed("description", d.get("description", ""), str, src),
        path=path, obstacles=obstacles, params=params, base_start=base_start, q_start=q_start,
        seed=_typed("seed", d.get("seed", 0), int, src),
        duration=_typed("duration", d.get("duration", 120.0), float, src),
        repeat=_typed("repeat", d.get("repeat", False), bool, src),
        source=src, world_obstacles=world_obstacles, start_error=start_error,
    )
    validate(sc)
    return sc


def validate(sc: Scenario) -> None:
    """The cross-field rules of docs/design.md ("Scenarios"); raises ScenarioError."""
    src, P = sc.source, sc.params.paper
    if sc.seed < 0:
        raise ScenarioError("seed", "must be >= 0", src)
    if not sc.duration > 0:
        raise ScenarioError("duration", "must be > 0 s", src)
    z = sc.path.max_abs_z()
    if z > P.z_max + 1e-12:
        raise ScenarioError("path", f"height |z| = {z:.3f} m exceeds the height restriction "
                            f"sqrt(R_UG^2 - R_LG^2) = {P.z_max:.3f} m", src)
    for i, o1 in enumerate(sc.obstacles):
        for j in range(i + 1, len(sc.obstacles)):
            gap = pair_distance(o1, sc.obstacles[j])
            if gap < 2 * P.R_U:
                raise ScenarioError(f"obstacles[{j}]", f"its field overlaps that of obstacles[{i}]: surfaces "
                                    f"{gap:.3f} m apart, need >= 2 R_U = {2 * P.R_U:.3f} m "
                                    "(at most one obstacle may influence any base position)", src)
    x, y, th = sc.base_start
    rb = np.array([x, y, 0.0])
    for where, obs in (("obstacles", sc.obstacles), ("world.obstacles", sc.world_obstacles or ())):
        for i, o in enumerate(obs):
            if o.distance(rb) < sc.params.plant.base_radius:
                raise ScenarioError("start.base", f"the base footprint overlaps {where}[{i}]", src)
    dx, dy, dth = sc.start_error
    if math.hypot(dx, dy) > START_ERROR_MAX_M or abs(dth) > START_ERROR_MAX_RAD:
        raise ScenarioError("world.start_error", f"|(dx, dy)| = {math.hypot(dx, dy):.3f} m and |dtheta| = "
                            f"{abs(dth):.3f} rad must be at most {START_ERROR_MAX_M} m and {START_ERROR_MAX_RAD} rad",
                            src)
    r_dgb = sc.path.p(0.0) - base_position(sc.base_start, sc.params.plant.mount_xy)
    d_sph, d_cyl = float(np.linalg.norm(r_dgb)), float(np.hypot(r_dgb[0], r_dgb[1]))
    if d_sph > REACH_MAX or d_cyl < REACH_MIN_CYL:
        raise ScenarioError("start", f"path start is out of the arm's reach from the base start (spherical "
                            f"{d_sph:.3f} m, max {REACH_MAX:.3f}; cylindrical {d_cyl:.3f} m, min {REACH_MIN_CYL})",
                            src)
    if not (d_cyl > P.R_min and d_sph < P.R_max):
        raise ScenarioError("start", f"path start must lie inside the bounds: cylindrical {d_cyl:.3f} m > R_min = "
                            f"{P.R_min} and spherical {d_sph:.3f} m < R_max = {P.R_max}", src)


def load(file: str | FilePath) -> Scenario:
    """Load and validate a scenario TOML file; every user error is a ScenarioError."""
    fp = FilePath(file)
    src = str(fp)
    try:
        text = fp.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError("file", f"cannot read: {e.strerror or e}", src) from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError("file", f"not valid TOML: {e}", src) from None
    return from_dict(d, name=fp.stem, src=src)
