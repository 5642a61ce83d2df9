import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.errors import ParamError
from common.paths import Circle, Line, Polyline, Sine

PATHS = [
    Line((0.6, 0.0, 0.0), (1.1, 0.2, 0.1)),
    Circle((0.0, 0.0, 0.1), 0.7, turns=1.0, phase=0.3),
    Sine((0.0, 0.0), amplitude=0.25, wavelength=1.5, length=3.0, height=-0.1),
    Polyline(((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.2))),
]


@pytest.mark.parametrize("path", PATHS, ids=lambda p: type(p).__name__)
@given(s=st.floats(0.001, 0.999))
def test_derivative_matches_finite_difference(path, s):
    h = 1e-6
    fd = (path.p(s + h) - path.p(s - h)) / (2 * h)
    if isinstance(path, Polyline) and np.any(np.abs(path._cum - s) < 2 * h):
        return  # corner: one-sided derivatives differ
    np.testing.assert_allclose(path.dp(s), fd, rtol=1e-5, atol=1e-6)


def test_arc_lengths_against_closed_forms():
    assert Line((0, 0, 0), (3, 4, 0)).arc_length == pytest.approx(5.0)
    assert Circle((0, 0, 0), 0.5, turns=2.0).arc_length == pytest.approx(2 * math.pi)
    assert Polyline(((0, 0, 0), (1, 0, 0), (1, 1, 0))).arc_length == pytest.approx(2.0)
    # a flat sine is a line
    assert Sine((0, 0), 0.0, 1.0, 3.0).arc_length == pytest.approx(3.0)
    # a sine is longer than its extent; compare with a dense polyline
    sine = Sine((0, 0), 0.25, 1.5, 3.0)
    pts = sine.sample(20001)
    assert sine.arc_length == pytest.approx(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum(), rel=1e-6)


def test_end_points_and_closure():
    sine = Sine((1.0, 2.0), 0.25, 1.5, 3.0, height=0.1)
    np.testing.assert_allclose(sine.p(0.0), [1.0, 2.0, 0.1])
    np.testing.assert_allclose(sine.p(1.0), [4.0, 2.0 + 0.25 * math.sin(2 * math.pi * 2.0), 0.1])
    assert Circle((0, 0, 0), 1.0, turns=1.0).closed
    assert not Circle((0, 0, 0), 1.0, turns=0.5).closed
    assert not Line((0, 0, 0), (1, 0, 0)).closed
    assert Polyline(((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 0))).closed


def test_polyline_is_arc_length_parametrised():
    pl = Polyline(((0, 0, 0), (1, 0, 0), (1, 3, 0)))
    np.testing.assert_allclose(pl.p(0.25), [1.0, 0.0, 0.0])
    assert pl.speed(0.1) == pytest.approx(pl.arc_length)
    assert pl.speed(0.9) == pytest.approx(pl.arc_length)


def test_max_abs_z():
    assert Sine((0, 0), 0.2, 1.0, 1.0, height=-0.25).max_abs_z() == pytest.approx(0.25)
    assert Line((0, 0, -0.3), (1, 0, 0.1)).max_abs_z() == pytest.approx(0.3)


@pytest.mark.parametrize("make", [
    lambda: Line((0, 0, 0), (0, 0, 0)),
    lambda: Line((0, 0, 0), (0, float("nan"), 0)),
    lambda: Circle((0, 0, 0), 0.0),
    lambda: Sine((0, 0), 0.1, 0.0, 1.0),
    lambda: Polyline(((0, 0, 0),)),
    lambda: Polyline(((0, 0, 0), (0, 0, 0))),
])
def test_bad_paths_are_refused(make):
    with pytest.raises(ParamError):
        make()


def test_resume_at_takes_the_path_up_at_the_nearest_point_of_the_first_near_stretch():
    line = Line((0.0, 0.0, 0.0), (10.0, 0.0, 0.0))
    assert line.resume_at(np.array([3.0, 0.02, 0.0]), 0.05) == pytest.approx(0.3)
    assert line.resume_at(np.array([0.0, 0.0, 0.0]), 0.05) == 0.0
    assert line.resume_at(np.array([10.0, 0.0, 0.0]), 0.05) == 1.0
    assert line.resume_at(np.array([3.0, 1.0, 0.0]), 0.05) == 0.0  # far from the path: from the start


def test_resume_at_on_a_closed_path_begins_at_the_start_not_at_the_end():
    c = Circle((0.0, 0.0, 0.0), 1.0)
    assert c.closed
    assert c.resume_at(c.p(0.0), 0.05) == 0.0
    assert c.resume_at(c.p(0.6), 0.05) == pytest.approx(0.6, abs=1e-3)
