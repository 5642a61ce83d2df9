"""The viewer's layout read back from a recording with Rerun's own reader (rerun.chunk.RrdReader): the blueprint the
bridge stores in telemetry.rrd, and the static styles of its series and labels. What the screenshots show is
checked in test_viewer.py; this is what the recording tells the viewer to draw."""

from __future__ import annotations

import itertools
import math
from collections import defaultdict

import numpy as np
import pytest
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from deploy.telemetry import blueprint as bp

#: the viewer's dark theme: the background of its views (sampled from a screenshot of rerun 0.41)
BACKGROUND = (13, 13, 13)
MIN_CONTRAST = 3.0  #: WCAG's contrast for graphics and large text: a line or label that stands out


def _merge(chunks) -> dict[str, dict[str, list]]:
    """entity -> component ("Archetype:field") -> its first row, from the chunks of one store."""
    out: dict[str, dict[str, list]] = defaultdict(dict)
    for ch in chunks:
        rb = ch.to_record_batch()
        for name in rb.schema.names:
            if ":" in name and not name.startswith("rerun."):
                out[ch.entity_path.lstrip("/")][name] = rb.column(name).to_pylist()[0]
    return out


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """(blueprint, static recording entities) of a synthetic run's telemetry.rrd."""
    from tests.deploy.conftest import record_synthetic

    run = record_synthetic(tmp_path_factory.mktemp("bp") / "run")
    reader = RrdReader(run.rrd)
    (store,) = reader.blueprints()
    static = _merge(ch for ch in RrdReader(run.rrd).stream() if ch.is_static)
    return _merge(reader.stream(store=store)), static, run.scenario


def _views(blue) -> dict[str, dict]:
    """view name -> {"class", "contents", "legend", "axis"} of every view of the blueprint."""
    out = {}
    for path, comps in blue.items():
        if path.count("/") == 1 and path.startswith("view/"):
            sub = {k: v for p, c in blue.items() if p.startswith(path + "/") for k, v in c.items()}
            out[comps["ViewBlueprint:display_name"][0]] = {
                "class": comps["ViewBlueprint:class_identifier"][0], "contents": sub.get("ViewContents:query"),
                "legend": (sub.get("PlotLegend:corner"), sub.get("PlotLegend:visible")),
                "axis": sub.get("TimeAxis:view_range")}
    return out


def _rgb(packed: int) -> tuple[int, int, int]:
    return (packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255


def contrast(a, b) -> float:
    """WCAG contrast ratio of two sRGB colours (0..255)."""
    def lum(c):
        lin = [(x / 255) / 12.92 if x / 255 <= 0.04045 else ((x / 255 + 0.055) / 1.055) ** 2.4 for x in c]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]
    hi, lo = sorted((lum(a), lum(b)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)


def test_the_recording_opens_at_its_end(stores):
    blue, _, _ = stores
    assert blue["time_panel"]["TimePanelBlueprint:play_state"] == [rrb.components.PlayState.Following.value]
    assert blue["time_panel"]["TimePanelBlueprint:timeline"] == [bp.TIMELINE]


def test_every_plotted_line_is_named_in_its_plots_legend(stores):
    blue, static, _ = stores
    plots = {n: v for n, v in _views(blue).items() if v["class"] == "TimeSeries" and n != "Loop health (ms, counts)"}
    assert set(plots) == {title for title, _, _ in bp.PLOTS}
    for name, v in plots.items():
        for entity in v["contents"]:
            names = static[entity]["SeriesLines:names"]
            width = len(bp.BOUNDS[entity][0]) if entity in bp.BOUNDS else 1  # the scalars logged per row
            assert len(names) == width and all(names), f"{name}: {entity} has lines without a name: {names}"
        corner, visible = v["legend"]
        assert visible == [True] and corner == [rrb.components.Corner2D.LeftTop.value], name
    # the distance plot lists the distances themselves, not only its thresholds
    dist = plots["Reference-base distance [m] (dead zone R_LG..R_UG)"]["contents"]
    assert {"metrics/ref_base_cyl", "metrics/ref_base_sph"} <= set(dist)


def test_legends_sit_left_of_the_data_in_plots_tall_enough_for_them(stores):
    blue, _, sc = stores
    views = _views(blue)
    margin = bp.legend_margin(sc)
    assert margin >= 0.3 * sc.duration  # LEGEND_SHARE of the width: left of t = 0, where no data is
    for title, _, _ in bp.PLOTS:
        (rng,) = views[title]["axis"]
        assert rng["start"] == pytest.approx(-margin * 1e9) and rng["end"] is None, title  # [ns]
    (shares,) = [c["ContainerBlueprint:row_shares"] for c in blue.values()
                 if c.get("ContainerBlueprint:display_name") == ["Plots"]]
    lines = [bp.legend_lines(contents) for _, contents, _ in bp.PLOTS]
    # each plot's share of the height grows with its legend: the six lines of the distance plot get the most room
    assert shares == [bp.ROW_BASE + n for n in lines] and max(shares) == shares[lines.index(max(lines))]


def test_colours_stand_out_from_the_dark_background(stores):
    _, static, _ = stores
    coloured = {e: c for e, c in static.items() if "SeriesLines:colors" in c or "Points3D:colors" in c
                or "LineStrips3D:colors" in c}
    assert {"metrics/base_speed", "bounds/distance", "world/obstacles/0/labels"} <= set(coloured)
    for entity, comps in coloured.items():
        for key in ("SeriesLines:colors", "Points3D:colors", "LineStrips3D:colors"):
            for packed in comps.get(key) or []:
                c = contrast(_rgb(packed), BACKGROUND)
                assert c >= MIN_CONTRAST, f"{entity}: colour {_rgb(packed)} has contrast {c:.1f} on the background"


def test_the_obstacle_labels_stand_apart(stores):
    _, static, sc = stores
    labels = static["world/obstacles/0/labels"]
    assert labels["Points3D:labels"] == list(bp.OBSTACLE_LABELS)
    pts = np.array(labels["Points3D:positions"])
    P = sc.params.paper
    # on their own contours, and apart by at least the gap between R_L and R_U (the closest two contours)
    o = sc.obstacles[0]
    for p, margin in zip(pts, (0.0, P.R_L, P.R_U)):
        assert o.distance(p[:2]) == pytest.approx(margin, abs=1e-3)
    for a, b in itertools.combinations(pts, 2):
        assert math.dist(a, b) >= min(P.R_U - P.R_L, P.R_L) - 1e-6, (a, b)
