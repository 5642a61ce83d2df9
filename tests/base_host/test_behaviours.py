"""The two base behaviours against the paper's statements (docs/method.md, "Base control", Figure 3)."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from base_host.behaviours import arm_coordination, arm_gain, obstacle_avoidance, obstacle_gain, sat
from common.params import PaperParams

P0 = PaperParams()
finite = st.floats(-3.0, 3.0, allow_nan=False)


@st.composite
def paper_params(draw):
    """Any valid PaperParams: six ordered radii, an obstacle field R_L < R_U, a speed bound."""
    radii = sorted(draw(st.lists(st.floats(0.1, 1.5), min_size=6, max_size=6, unique=True)))
    assume(min(np.diff(radii)) > 1e-3)
    r_l = draw(st.floats(0.05, 1.0))
    r_u = r_l + draw(st.floats(0.01, 1.0))
    v_max = draw(st.floats(0.01, 2.0))
    return PaperParams(*radii, V_max=v_max, R_L=r_l, R_U=r_u, v_ref=0.5 * v_max)


def test_sat_clips_to_unit_interval():
    assert [sat(x) for x in (-2.0, 0.0, 0.3, 1.0, 7.0)] == [0.0, 0.0, 0.3, 1.0, 1.0]


def test_figure_3_shape_at_the_papers_values():
    """z = 0: full back-off up to R_LA, zero in (R_LG, R_UG), full approach beyond R_UA, linear between."""
    g = lambda d: arm_gain(d, d, P0)  # noqa: E731
    assert g(0.30) == g(P0.R_LA) == -1.0
    assert g(0.5 * (P0.R_LA + P0.R_LG)) == pytest.approx(-0.5)
    assert g(P0.R_LG) == g(0.60) == g(P0.R_UG) == 0.0
    assert g(0.5 * (P0.R_UG + P0.R_UA)) == pytest.approx(0.5)
    assert g(P0.R_UA) == g(0.9) == 1.0


@given(paper_params(), st.lists(st.floats(0.0, 2.0), min_size=2, max_size=40))
def test_gain_is_monotone_and_continuous_in_distance(P, ds):
    """Figure 3: the gain against distance never decreases and is Lipschitz (no jumps)."""
    ds = sorted(ds)
    g = [arm_gain(d, d, P) for d in ds]
    assert all(b >= a for a, b in zip(g, g[1:]))
    lip = 1.0 / min(P.R_LG - P.R_LA, P.R_UA - P.R_UG)
    for d1, d2, g1, g2 in zip(ds, ds[1:], g, g[1:]):
        assert g2 - g1 <= lip * (d2 - d1) + 1e-12


@given(paper_params(), finite, finite, st.floats(-0.5, 0.5))
def test_arm_coordination_is_bounded_and_horizontal(P, x, y, z):
    v = arm_coordination(np.array([x, y, z]), P)
    assert v.shape == (2,) and np.all(np.isfinite(v))
    assert np.linalg.norm(v) <= P.V_max * (1 + 1e-12)
    assert abs(v[0] * y - v[1] * x) <= 1e-9 * (abs(x) + abs(y) + 1)  # along the projection r~_dgb


@given(paper_params(), st.floats(0.0, 2 * math.pi), st.floats(1e-3, 1 - 1e-3), st.floats(-0.99, 0.99))
def test_dead_zone_is_exactly_zero(P, phi, a, b):
    """Inside (R_LG, R_UG) (height restriction holding) the base does not move at all (not merely ~0)."""
    z = b * P.z_max
    d_cyl = P.R_LG + a * (math.sqrt(P.R_UG**2 - z * z) - P.R_LG)
    v = arm_coordination(np.array([d_cyl * math.cos(phi), d_cyl * math.sin(phi), z]), P)
    assert v[0] == 0.0 and v[1] == 0.0


@given(paper_params(), st.floats(0.0, 2 * math.pi), st.floats(0.0, 3.0), st.floats(-1.0, 1.0))
def test_direction_approaches_when_far_and_backs_off_when_close(P, phi, d_cyl, b):
    z = b * P.z_max
    assume(d_cyl > 1e-6)
    u = np.array([math.cos(phi), math.sin(phi)])
    v = arm_coordination(np.array([*(d_cyl * u), z]), P)
    d_sph = math.hypot(d_cyl, z)
    if d_sph > P.R_UG:
        assert v @ u > 0 or d_sph - P.R_UG < 1e-12
    elif d_cyl < P.R_LG:
        assert v @ u < 0 or P.R_LG - d_cyl < 1e-12
    if d_sph >= P.R_UA:
        assert np.linalg.norm(v) == pytest.approx(P.V_max)
    if d_cyl <= P.R_LA:
        assert np.linalg.norm(v) == pytest.approx(P.V_max)


@given(paper_params(), st.floats(-1.0, 1.0), st.floats(0.0, 3.0))
def test_height_restriction_keeps_approach_and_back_off_apart(P, b, d_cyl):
    """With |z| <= sqrt(R_UG^2 - R_LG^2) the base is never asked to approach and to back off at once."""
    z = b * P.z_max
    approach = math.hypot(d_cyl, z) > P.R_UG
    back_off = d_cyl < P.R_LG
    assert not (approach and back_off and P.R_LG - d_cyl > 1e-9 and math.hypot(d_cyl, z) - P.R_UG > 1e-9)


@given(st.floats(1.05, 3.0), st.lists(st.floats(0.0, 2.0), min_size=2, max_size=30))
def test_broken_height_restriction_balances_instead_of_chattering(k, ds):
    """|z| above the restriction: the gain still grows with d_cyl and crosses zero once (a balance distance)."""
    z = k * P0.z_max
    ds = sorted(ds)
    g = [arm_gain(math.hypot(d, z), d, P0) for d in ds]
    assert all(b >= a for a, b in zip(g, g[1:]))
    assert arm_gain(math.hypot(0.0, z), 0.0, P0) <= 0.0 <= arm_gain(math.hypot(5.0, z), 5.0, P0)


def test_reference_on_the_axis_gives_zero_not_nan():
    for r in ([0.0, 0.0, 0.2], [0.0, 0.0, 0.0], [1e-15, -1e-15, 0.1]):
        v = arm_coordination(np.array(r), P0)
        assert np.all(np.isfinite(v)) and np.all(v == 0.0)
    assert np.linalg.norm(arm_coordination(np.array([1e-9, 0.0, 0.0]), P0)) == pytest.approx(P0.V_max)


# ---------------------------------------------------------------- obstacle avoidance

@given(paper_params(), st.lists(st.floats(0.0, 3.0), min_size=2, max_size=40))
def test_obstacle_gain_monotone_continuous_saturated(P, ds):
    ds = sorted(ds)
    g = [obstacle_gain(d, P) for d in ds]
    assert all(b <= a for a, b in zip(g, g[1:]))
    for d1, d2, g1, g2 in zip(ds, ds[1:], g, g[1:]):
        assert g1 - g2 <= (d2 - d1) / (P.R_U - P.R_L) + 1e-12
    for d, gd in zip(ds, g):
        if d <= P.R_L:
            assert gd == 1.0
        if d >= P.R_U:
            assert gd == 0.0


@given(paper_params(), finite, finite, finite, finite)
def test_obstacle_field_points_away_with_the_papers_norm(P, bx, by, ox, oy):
    r_b, p_o = np.array([bx, by, 0.0]), np.array([ox, oy])
    v = obstacle_avoidance(r_b, p_o, P)
    assert v.shape == (2,) and np.all(np.isfinite(v))
    d = math.hypot(bx - ox, by - oy)
    assume(d > 1e-9)
    n = (r_b[:2] - p_o) / d
    assert np.linalg.norm(v) == pytest.approx(P.V_max * obstacle_gain(d, P), abs=1e-12)
    assert abs(v[0] * n[1] - v[1] * n[0]) <= 1e-9 and v @ n >= 0.0


def test_obstacle_at_the_base_or_absent_gives_zero():
    assert np.all(obstacle_avoidance(np.array([1.0, 2.0]), np.array([1.0, 2.0]), P0) == 0.0)
    assert np.all(obstacle_avoidance(np.array([1.0, 2.0]), None, P0) == 0.0)
    v = obstacle_avoidance(np.array([0.0, 0.0]), np.array([0.1, 0.0]), P0)
    assert v == pytest.approx([-P0.V_max, 0.0])
