"""The Rerun blueprint: how a recording opens in the viewer (docs/design.md, "Telemetry (Rerun)").

Left, two thirds of the width: the 3-D scene (``world/...``: the robot model, gripper, reference,
path, obstacles with their R_L / R_U circles, laser, the landmarks the localisation matched, trails). Right, a
tab of time plots on the ``sim_time`` timeline: gripper error (true and estimated), reference-base distances with the
dead-zone bounds, s and C, clearance with R_L / R_U, base speed with V_max; a second tab with the
loop health and the event log. :func:`log_static` logs what never changes: the path, the
obstacles with their field circles, the base footprint, and the names and colours of the series.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.encodings import TimeRange

from common.scenario import Scenario
from deploy.telemetry import scene

TIMELINE = "sim_time"


def eye(scenario: Scenario | None) -> rrb.EyeControls3D | None:
    """A 3-D camera looking at the middle of the path from behind its start, up and to the side."""
    if scenario is None:
        return None
    pts = scenario.path.sample(50)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    span = float(max(np.max(hi - lo), 1.0))
    position = centre + np.array([-0.35 * span, -0.9 * span, 0.7 * span])
    return rrb.EyeControls3D(position=position, look_target=centre - np.array([0.0, 0.0, 0.3]), eye_up=[0.0, 0.0, 1.0])


def _plot(name: str, contents: list[str], **kw) -> rrb.TimeSeriesView:
    """A time plot over the whole run: data of every time and an x axis that opens on all of it (the default
    view follows the cursor with a window of recent time, which opens at -20 s)."""
    every = rrb.TimeRangeBoundary.infinite()
    return rrb.TimeSeriesView(name=name, origin="/", contents=contents,
                              time_ranges=rrb.VisibleTimeRange(TIMELINE, start=every, end=every),
                              axis_x=rrb.archetypes.TimeAxis(view_range=TimeRange(start=every, end=every)), **kw)


def blueprint(scenario: Scenario | None = None) -> rrb.Blueprint:
    """The remanip layout; ``scenario`` (optional) aims the 3-D camera at its path."""
    scene = rrb.Spatial3DView(name="Scene", origin="/world", eye_controls=eye(scenario),
                              line_grid=rrb.LineGrid3D(visible=True, spacing=0.5))
    plots = rrb.Vertical(
        _plot("Gripper error [m]", ["metrics/gripper_error", "metrics/gripper_error_est"]),
        _plot("Reference-base distance [m] (dead zone R_LG..R_UG)",
              ["metrics/ref_base_cyl", "metrics/ref_base_sph", "bounds/distance"]),
        _plot("Progress s, coordination C", ["metrics/s", "metrics/C"], axis_y=rrb.ScalarAxis(range=(-0.05, 1.05))),
        _plot("Clearance [m] (R_L, R_U)", ["metrics/clearance", "bounds/clearance"]),
        _plot("Base speed [m/s] (V_max)", ["metrics/base_speed", "bounds/speed"]),
        name="Plots",
    )
    health = rrb.Vertical(
        rrb.TimeSeriesView(name="Loop health (ms, counts)", origin="/health"),
        rrb.TextLogView(name="Events", origin="/events"),
        name="Health",
    )
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Tabs(plots, health, active_tab=0), column_shares=[3, 2]),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=True,
    )


#: entity -> (series name, colour) of the telemetry time series
SERIES = {"metrics/gripper_error": ("||r_dg - r_g|| (true)", (220, 60, 60)),
          "metrics/gripper_error_est": ("||r_dg - r_g|| (estimate)", (120, 120, 220)),
          "metrics/ref_base_cyl": ("cylindrical ||r~_dgb||", (40, 120, 220)),
          "metrics/ref_base_sph": ("spherical ||r_dgb||", (20, 170, 120)),
          "metrics/clearance": ("clearance", (200, 60, 200)),
          "metrics/base_speed": ("||v_b||", (60, 60, 60)),
          "metrics/s": ("s", (40, 120, 220)),
          "metrics/C": ("C", (230, 140, 20))}
OBSTACLE_COLOURS = [(200, 30, 30), (230, 120, 30), (230, 200, 60)]  #: obstacle, R_L, R_U
BASE_COLOUR, GRIPPER_COLOUR, REF_COLOUR = (40, 90, 200), (220, 60, 60), (40, 200, 40)
LANDMARK_COLOUR = (0, 200, 230)  #: the landmarks the laser localisation matched (world/landmarks/matched)


def log_static(rec: rr.RecordingStream, scenario: Scenario) -> None:
    """Log the static part of the recording: scene geometry and series styles."""
    P, pp = scenario.params.paper, scenario.params.plant
    rec.log("world/path", rr.LineStrips3D([scenario.path.sample(400)], colors=[(150, 150, 150)], radii=0.004),
            static=True)
    for i, o in enumerate(scenario.obstacles):
        strips = [scene.on_floor(scene.outline(o, m)) for m in (0.0, P.R_L, P.R_U)]
        rec.log(f"world/obstacles/{i}", rr.LineStrips3D(strips, colors=OBSTACLE_COLOURS, radii=0.006,
                                                          labels=["obstacle", "R_L", "R_U"]), static=True)
    foot = scene.on_floor(scene.circle((0.0, 0.0), pp.base_radius))
    heading = np.array([[0.0, 0.0, scene.FLOOR_Z], [pp.base_radius, 0.0, scene.FLOOR_Z]])
    rec.log("world/base/footprint", rr.LineStrips3D([foot, heading], colors=[BASE_COLOUR], radii=0.008), static=True)
    rec.log("world/gripper", rr.Points3D.from_fields(radii=0.02, colors=[GRIPPER_COLOUR]), static=True)
    rec.log("world/ref", rr.Points3D.from_fields(radii=0.015, colors=[REF_COLOUR]), static=True)
    rec.log("world/laser", rr.Points3D.from_fields(radii=0.01, colors=[(90, 160, 90)]), static=True)
    for path, (label, colour) in SERIES.items():
        rec.log(path, rr.SeriesLines(names=label, colors=[colour]), static=True)
    grey = [(150, 150, 150)]
    rec.log("bounds/distance", rr.SeriesLines(names=["R_min", "R_LG", "R_UG", "R_max"], colors=grey * 4), static=True)
    rec.log("bounds/clearance", rr.SeriesLines(names=["R_L", "R_U"], colors=grey * 2), static=True)
    rec.log("bounds/speed", rr.SeriesLines(names=["V_max"], colors=grey), static=True)
    for path, names in (("state/ref", ["x", "y", "z"]), ("state/gripper", ["x", "y", "z"]),
                        ("state/base", ["x", "y", "theta"]), ("state/odom", ["x", "y", "theta"]),
                        ("state/cmd_vel", ["vx", "vy", "omega"])):
        rec.log(path, rr.SeriesLines(names=names), static=True)
