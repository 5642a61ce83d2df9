"""Arbitration and the anti-deadlock rule (docs/method.md, "Arbitration") against the paper's claims."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from base_host.arbitration import BOUNDARY, BOUNDED, SUM, arbitrate, bounded_sum, choose_side, deadlock
from base_host.behaviours import arm_coordination, obstacle_avoidance
from common.obstacles import CircleObstacle, WallObstacle
from common.params import BaseParams, PaperParams

P = PaperParams()
B = BaseParams()
angle = st.floats(0.0, 2 * math.pi)
unit = st.floats(0.0, 1.0)
side = st.sampled_from([-1, 0, 1])
hold = st.booleans()


def polar(r, a):
    return np.array([r * math.cos(a), r * math.sin(a)])


@given(unit, angle, st.floats(0.0, P.R_L), angle, side, hold)
def test_within_R_L_the_command_never_points_towards_the_obstacle(k, a_ba, d, a_n, s, h):
    """n . v_b >= 0 for every v_ba with ||v_ba|| <= V_max (the paper's consequence of equal bounds)."""
    v_ba = polar(k * P.V_max, a_ba)
    n = polar(1.0, a_n)
    v_bo = obstacle_avoidance(np.zeros(2), -d * n, P)  # obstacle's closest point at distance d along -n
    if d < 1e-12:
        return
    assert v_bo == pytest.approx(P.V_max * n)
    v_b = arbitrate(v_ba, v_bo, P, BaseParams(boundary_hold=h), s).v_b
    assert n @ v_b >= -1e-12


@given(st.floats(-0.9, 0.9), st.floats(-0.9, 0.9), st.floats(-0.3, 0.3), angle, st.floats(0.005, 0.3),
       st.floats(0.05, 0.6), side)
def test_a_whole_step_never_brings_the_base_closer_inside_R_L(x, y, z, a, clear, radius, s):
    """Disc obstacle, base within R_L of it, any reference: after a 0.5 s step the clearance has not shrunk."""
    obs = CircleObstacle((0.0, 0.0), radius)
    r_b = polar(radius + clear, a)
    v_ba = arm_coordination(np.array([x, y, z]), P)
    v_bo = obstacle_avoidance(r_b, obs.closest_point(r_b), P)
    v_b = arbitrate(v_ba, v_bo, P, B, s).v_b
    for t in (0.1, 0.5, 2.0):
        assert obs.distance(r_b + t * v_b) >= obs.distance(r_b) - 1e-12


@given(st.floats(-0.9, 0.9), st.floats(-0.9, 0.9), st.floats(0.01, 0.3), st.floats(-2.0, 4.0), side)
def test_same_for_a_wall(x, y, clear, along, s):
    wall = WallObstacle((0.0, 0.0), (2.0, 0.0), 0.1)
    r_b = np.array([along, 0.0])
    r_b[1] = clear + 0.05 if 0.0 <= along <= 2.0 else 0.0
    if wall.distance(r_b) > P.R_L or wall.distance(r_b) <= 0:
        return
    v_ba = arm_coordination(np.array([x, y, 0.0]), P)
    v_bo = obstacle_avoidance(r_b, wall.closest_point(r_b), P)
    v_b = arbitrate(v_ba, v_bo, P, B, s).v_b
    assert wall.distance(r_b + 0.5 * v_b) >= wall.distance(r_b) - 1e-12


@given(st.floats(0.0, 1.0), angle, st.floats(0.0, 1.0), angle, side, hold)
def test_command_never_exceeds_V_max(k1, a1, k2, a2, s, h):
    v_b = arbitrate(polar(k1 * P.V_max, a1), polar(k2 * P.V_max, a2), P, BaseParams(boundary_hold=h), s).v_b
    assert np.linalg.norm(v_b) <= P.V_max * (1 + 1e-12)


@given(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0))
def test_bounded_sum_is_bounded_for_any_input(a, b, c, d):
    v, scaled = bounded_sum(np.array([a, b]), np.array([c, d]), P.V_max)
    assert np.linalg.norm(v) <= P.V_max * (1 + 1e-12)
    assert scaled == (math.hypot(a + c, b + d) > P.V_max)


@given(angle, st.floats(1e-9, 1 - 1e-9), side, hold)
def test_dead_zone_without_obstacle_is_exactly_zero(phi, a, s, h):
    d = P.R_LG + a * (P.R_UG - P.R_LG)
    v_ba = arm_coordination(np.array([d * math.cos(phi), d * math.sin(phi), 0.0]), P)
    v_bo = obstacle_avoidance(np.zeros(2), None, P)
    arb = arbitrate(v_ba, v_bo, P, BaseParams(boundary_hold=h), s)
    assert arb.v_b[0] == 0.0 and arb.v_b[1] == 0.0 and arb.rule == SUM and arb.side == 0


def test_plain_sum_has_the_unstable_stationary_point():
    """Why the rule exists: reference straight behind the obstacle, both at full speed, the sum is zero."""
    v_ba = arm_coordination(np.array([2.0, 0.0, 0.0]), P)
    v_bo = obstacle_avoidance(np.zeros(2), np.array([0.25, 0.0]), P)
    assert np.linalg.norm(bounded_sum(v_ba, v_bo, P.V_max)[0]) < 1e-15


@given(angle, st.floats(0.0, 0.9), st.floats(0.0, 2 * math.pi), st.floats(0.0, P.R_L))
def test_rule_fires_in_floating_point_and_goes_along_the_boundary(phi, e, a_e, d):
    """Inside the band (not only at exact equality) the command is perpendicular to v_bo with norm V_max."""
    u = polar(1.0, phi)
    v_bo = obstacle_avoidance(np.zeros(2), max(d, 1e-3) * u, P)  # obstacle ahead along u: v_bo = -V_max u
    v_ba = P.V_max * u + polar(e * B.deadlock_tol / 2, a_e)
    v_ba *= min(1.0, P.V_max / np.linalg.norm(v_ba))
    assert deadlock(v_ba, v_bo, P.V_max, B.deadlock_tol)
    arb = arbitrate(v_ba, v_bo, P, B)
    assert arb.rule == BOUNDARY and arb.side in (-1, 1)
    assert np.linalg.norm(arb.v_b) == pytest.approx(P.V_max)
    assert abs(arb.v_b @ v_bo) <= 1e-12


def test_rule_does_not_fire_outside_the_band():
    u = np.array([1.0, 0.0])
    v_bo = -P.V_max * u
    assert not deadlock(0.5 * P.V_max * u, v_bo, P.V_max, B.deadlock_tol)  # arm not pulling at full speed
    assert not deadlock(P.V_max * np.array([0.0, 1.0]), v_bo, P.V_max, B.deadlock_tol)  # not opposed
    assert not deadlock(P.V_max * u, np.zeros(2), P.V_max, B.deadlock_tol)  # v_bo = 0
    assert arbitrate(P.V_max * u, 0.5 * v_bo, P, B).rule == SUM
    assert arbitrate(P.V_max * u, polar(P.V_max, 0.3), P, B).rule == BOUNDED


def test_side_follows_the_lean_and_ties_go_to_boundary_side():
    v_bo = np.array([-P.V_max, 0.0])  # obstacle at +x; ccw tangent J n = (0, -1)
    lean_down = P.V_max * np.array([math.cos(0.1), -math.sin(0.1)])
    assert choose_side(lean_down, v_bo, B) == 1
    assert choose_side(lean_down * [1, -1], v_bo, B) == -1
    straight = np.array([P.V_max, 0.0])
    assert choose_side(straight, v_bo, BaseParams(boundary_side=1)) == 1
    assert choose_side(straight, v_bo, BaseParams(boundary_side=-1)) == -1


@pytest.mark.parametrize("h", [True, False])
def test_side_is_latched_while_the_rule_is_active(h):
    """Once chosen, the side is kept although the lean changes sign: the base cannot dither between sides."""
    Bh = BaseParams(boundary_hold=h)
    v_bo = np.array([-P.V_max, 0.0])
    leans = [0.04, -0.04, 0.04, -0.04]
    arb = arbitrate(P.V_max * np.array([math.cos(leans[0]), math.sin(leans[0])]), v_bo, P, Bh)
    first = arb.side
    for lean in leans[1:]:
        arb = arbitrate(P.V_max * np.array([math.cos(lean), math.sin(lean)]), v_bo, P, Bh, arb.side)
        assert arb.rule == BOUNDARY and arb.side == first


def test_hold_keeps_following_while_blocked_and_releases_when_clear():
    v_bo = np.array([-0.1, 0.0])  # half strength: outside the band
    pulled_in = P.V_max * np.array([math.cos(0.5), math.sin(0.5)])  # v_ba . n < 0: still blocked
    held = arbitrate(pulled_in, v_bo, P, B, side=-1)
    assert held.rule == BOUNDARY and held.side == -1 and held.v_b == pytest.approx([0.0, P.V_max])
    assert arbitrate(pulled_in, v_bo, P, BaseParams(boundary_hold=False), side=-1).side == 0
    clear = P.V_max * np.array([0.0, 1.0])  # v_ba . n = 0: the way is clear
    assert arbitrate(clear, v_bo, P, B, side=-1).rule != BOUNDARY
    assert arbitrate(pulled_in, np.zeros(2), P, B, side=-1).side == 0  # out of the field
