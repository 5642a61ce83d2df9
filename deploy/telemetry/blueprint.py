"""The Rerun blueprint: how a recording opens in the viewer (docs/design.md, "Telemetry (Rerun)").

Left, two thirds of the width: the 3-D scene (``world/...``: the robot model, gripper, reference,
path, obstacles with their R_L / R_U circles, laser, the landmarks the localisation matched, trails). Right, a
tab of time plots on the ``sim_time`` timeline: gripper error (true and estimated), reference-base distances with the
dead-zone bounds, s and C, clearance with R_L / R_U, base speed with V_max; a second tab with the
loop health and the event log. :func:`log_static` logs what never changes: the path, the
obstacles with their field circles and their labels, the base footprint, and the names and colours of the series.

Readable by construction (tests/deploy/telemetry/test_blueprint.py reads it back from a recording): a recording
opens at its end (:data:`PLAY_STATE`), so the trails of the base and the gripper show the whole run; each plot's x
axis starts :func:`legend_margin` before t = 0, where its legend sits over no data; each plot's height grows with
its legend's lines; the labels of an obstacle's circles stand apart (:func:`deploy.telemetry.scene.label_points`);
every line's colour stands out from the dark background.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.encodings import TimeRange

from common.scenario import Scenario
from deploy.telemetry import scene

TIMELINE = "sim_time"
#: a recording opens at its end (its newest data), where the trails and the plots show the whole run; a live
#: viewer follows the run as it grows
PLAY_STATE = "following"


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


def legend_margin(scenario: Scenario | None) -> float:
    """[s] of time before t = 0 that every plot's x axis shows: no data is ever there, so the legend, in the plot's
    left corner, hides none (:data:`LEGEND_SHARE` of the longest run's width, the scenario's duration)."""
    duration = scenario.duration if scenario is not None else 120.0
    return LEGEND_SHARE / (1.0 - LEGEND_SHARE) * duration


def _plot(name: str, contents: list[str], margin: float, **kw) -> rrb.TimeSeriesView:
    """A time plot over the whole run: data of every time, and an x axis that opens on all of it from ``margin``
    [s] before t = 0, where the legend sits (the default view follows the cursor with a window of recent time, which
    opens at -20 s)."""
    every = rrb.TimeRangeBoundary.infinite()
    start = rrb.TimeRangeBoundary.absolute(seconds=-margin)
    return rrb.TimeSeriesView(name=name, origin="/", contents=contents,
                              time_ranges=rrb.VisibleTimeRange(TIMELINE, start=every, end=every),
                              axis_x=rrb.archetypes.TimeAxis(view_range=TimeRange(start=start, end=every)),
                              plot_legend=rrb.PlotLegend(LEGEND_CORNER, visible=True), **kw)


def legend_lines(contents: list[str]) -> int:
    """How many lines the legend of a plot of ``contents`` lists (a bounds entity has one per bound)."""
    return sum(len(BOUNDS[c][0]) if c in BOUNDS else 1 for c in contents)


def blueprint(scenario: Scenario | None = None, play_state: str = PLAY_STATE) -> rrb.Blueprint:
    """The remanip layout; ``scenario`` (optional) aims the 3-D camera at its path. ``play_state``: where the
    time cursor opens, "following" at the newest data (the end of a recording), "paused" at its start."""
    scene = rrb.Spatial3DView(name="Scene", origin="/world", eye_controls=eye(scenario),
                              line_grid=rrb.LineGrid3D(visible=True, spacing=0.5))
    m = legend_margin(scenario)
    plots = rrb.Vertical(
        *(_plot(title, contents, m, **({"axis_y": rrb.ScalarAxis(range=y)} if y else {}))
          for title, contents, y in PLOTS),
        row_shares=[ROW_BASE + legend_lines(contents) for _, contents, _ in PLOTS],  # room for every legend line
        name="Plots",
    )
    health = rrb.Vertical(
        rrb.TimeSeriesView(name="Loop health (ms, counts)", origin="/health"),
        rrb.TextLogView(name="Events", origin="/events"),
        name="Health",
    )
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Tabs(plots, health, active_tab=0), column_shares=[3, 2]),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed", play_state=play_state),
        collapse_panels=True,
    )


#: entity -> (series name, colour) of the telemetry time series: names short (the plot's title says what is
#: plotted, the legend tells its lines apart), colours legible on the viewer's dark background (test_blueprint.py)
SERIES = {"metrics/gripper_error": ("true ||r_dg - r_g||", (235, 80, 80)),
          "metrics/gripper_error_est": ("arm's estimate", (140, 150, 255)),
          "metrics/ref_base_cyl": ("cylindrical ||r~_dgb||", (80, 160, 255)),
          "metrics/ref_base_sph": ("spherical ||r_dgb||", (40, 210, 150)),
          "metrics/clearance": ("clearance", (230, 100, 230)),
          "metrics/base_speed": ("||v_b||", (90, 210, 250)),
          "metrics/s": ("s", (80, 160, 255)),
          "metrics/C": ("C", (240, 160, 40))}
#: [ui points] lines wider than the 1.5 of the others: near the path's height ||r~_dgb|| and ||r_dgb|| coincide, and
#: the wide line shows around the narrow one
WIDTHS = {"metrics/ref_base_cyl": 3.5}
#: entity -> (names, colours) of the bounds drawn in the plots: the dead zone's bounds in one hue, the reach limits
#: (R_min, R_max) in another, the obstacle's field (R_L, R_U) in the colours of its circles in the scene
BOUNDS = {"bounds/distance": (["R_min", "R_LG", "R_UG", "R_max"],
                              [(150, 150, 150), (210, 210, 120), (210, 210, 120), (150, 150, 150)]),
          "bounds/clearance": (["R_L", "R_U"], [(240, 140, 50), (235, 215, 80)]),
          "bounds/speed": (["V_max"], [(170, 170, 170)])}
#: the time plots: (title with the quantity and its unit, entities, fixed y range or None)
PLOTS = (("Gripper error [m]", ["metrics/gripper_error", "metrics/gripper_error_est"], None),
         ("Reference-base distance [m] (dead zone R_LG..R_UG)",
          ["metrics/ref_base_cyl", "metrics/ref_base_sph", "bounds/distance"], None),
         ("Path parameter s [-], coordination factor C [-]", ["metrics/s", "metrics/C"], (-0.05, 1.05)),
         ("Clearance to the obstacles [m] (R_L, R_U)", ["metrics/clearance", "bounds/clearance"], None),
         ("Base speed [m/s] (V_max)", ["metrics/base_speed", "bounds/speed"], None))
LEGEND_CORNER = rrb.components.Corner2D.LeftTop
ROW_BASE = 3  #: [legend lines] a plot's height before its legend's lines are added (the shares of the plots' rows)
LEGEND_SHARE = 0.25  #: [-] of a plot's width left of t = 0 for its legend (its widest name fits in it)
OBSTACLE_COLOURS = [(235, 60, 60), (240, 140, 50), (235, 215, 80)]  #: obstacle, R_L, R_U
OBSTACLE_LABELS = ("obstacle", "R_L", "R_U")
BASE_COLOUR, GRIPPER_COLOUR, REF_COLOUR = (70, 130, 240), (235, 80, 80), (40, 200, 40)
LANDMARK_COLOUR = (0, 200, 230)  #: the landmarks the laser localisation matched (world/landmarks/matched)


def log_static(rec: rr.RecordingStream, scenario: Scenario) -> None:
    """Log the static part of the recording: scene geometry and series styles."""
    P, pp = scenario.params.paper, scenario.params.plant
    rec.log("world/path", rr.LineStrips3D([scenario.path.sample(400)], colors=[(150, 150, 150)], radii=0.004),
            static=True)
    for i, o in enumerate(scenario.obstacles):
        outlines = [scene.outline(o, m) for m in (0.0, P.R_L, P.R_U)]
        rec.log(f"world/obstacles/{i}", rr.LineStrips3D([scene.on_floor(c) for c in outlines],
                                                          colors=OBSTACLE_COLOURS, radii=0.006), static=True)
        # the labels apart from each other: the obstacle's at its near side, R_L's and R_U's on the right of their
        # circles (concentric circles: labels at their centres would sit on each other)
        rec.log(f"world/obstacles/{i}/labels",
                rr.Points3D(scene.on_floor(np.array(scene.label_points(outlines))), radii=0.012,
                            colors=OBSTACLE_COLOURS, labels=list(OBSTACLE_LABELS), show_labels=True), static=True)
    foot = scene.on_floor(scene.circle((0.0, 0.0), pp.base_radius))
    heading = np.array([[0.0, 0.0, scene.FLOOR_Z], [pp.base_radius, 0.0, scene.FLOOR_Z]])
    rec.log("world/base/footprint", rr.LineStrips3D([foot, heading], colors=[BASE_COLOUR], radii=0.008), static=True)
    rec.log("world/gripper", rr.Points3D.from_fields(radii=0.02, colors=[GRIPPER_COLOUR]), static=True)
    rec.log("world/ref", rr.Points3D.from_fields(radii=0.015, colors=[REF_COLOUR]), static=True)
    rec.log("world/laser", rr.Points3D.from_fields(radii=0.01, colors=[(90, 160, 90)]), static=True)
    for path, (label, colour) in SERIES.items():
        rec.log(path, rr.SeriesLines(names=label, colors=[colour], widths=WIDTHS.get(path, 1.5)), static=True)
    for path, (names, colours) in BOUNDS.items():
        rec.log(path, rr.SeriesLines(names=names, colors=colours), static=True)
    for path, names in (("state/ref", ["x", "y", "z"]), ("state/gripper", ["x", "y", "z"]),
                        ("state/base", ["x", "y", "theta"]), ("state/odom", ["x", "y", "theta"]),
                        ("state/cmd_vel", ["vx", "vy", "omega"])):
        rec.log(path, rr.SeriesLines(names=names), static=True)
